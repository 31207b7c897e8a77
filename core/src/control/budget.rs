//! The servo thread's compute budget. Every session runs on the one servo thread, so a
//! session whose tick is dear (a scenario may ask for up to 1000 plant substeps a tick) takes
//! time from every other. Admission therefore estimates a session's work per tick from its
//! scenario and a [`CostModel`] the server measured on its own machine at start, and refuses a
//! session that would push the admitted sessions' sum past the budget, or its credential's
//! sessions past their share of it: no user can take the servo thread from another.

use crate::sim::scenario::Scenario;

/// What a tick costs on this machine (ns), as the server measured it at start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostModel {
    /// A teleoperation session's tick without its plant: the law, the watchdog, the
    /// bookkeeping.
    pub base_ns: f64,
    /// One substep of a simulated slave's plant.
    pub per_substep_ns: f64,
    /// A slave-side task's tick (the dearest built-in task, measured).
    pub task_ns: f64,
}

impl CostModel {
    /// A teleoperation session of `sc`: a driven slave (an arm driver, a ROS 2 arm) has no
    /// plant on the servo thread.
    pub fn teleop(&self, sc: &Scenario) -> f64 {
        let driven = sc.slave.driver.is_some() || sc.slave.ros2.is_some();
        let substeps = if driven { 0 } else { sc.run.plant_substeps };
        self.base_ns + substeps as f64 * self.per_substep_ns
    }
}

/// How much of each servo period sessions may take.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Budget {
    /// Work per tick all sessions together may take (ns): a share of the period, the rest left
    /// for the loop itself and the wake-up's jitter.
    pub capacity_ns: f64,
    /// The part of `capacity_ns` one credential's sessions may take together, in (0, 1].
    pub per_credential: f64,
    pub model: CostModel,
}

impl Budget {
    /// 60 % of the period for sessions, at most half of that for one credential.
    pub fn for_period(period_ns: f64, model: CostModel) -> Self {
        Self { capacity_ns: 0.6 * period_ns, per_credential: 0.5, model }
    }

    /// The most a running session estimated at `cost` (ns) may take a tick before the servo
    /// thread ends it: four times its estimate or 50 µs more, whichever is more (the estimate
    /// is a model's, and a tick's cost moves with the law's state and the caches), but never
    /// more than one credential's share. A session near that limit already takes time the
    /// others were promised.
    pub fn running_limit(&self, cost: f64) -> f64 {
        (4.0 * cost).max(cost + 50_000.0).min(self.per_credential * self.capacity_ns)
    }

    /// Why a session costing `cost` cannot be admitted beside sessions costing `used` in all,
    /// `mine` of them its credential's; None: it can.
    pub fn refusal(&self, cost: f64, used: f64, mine: f64) -> Option<String> {
        let us = |ns: f64| ns / 1e3;
        let share = self.per_credential * self.capacity_ns;
        if cost > share {
            Some(format!(
                "this session would need about {:.0} µs of the servo thread a tick, more than one credential's share ({:.0} µs of the {:.0} µs budget): ask for fewer plant substeps",
                us(cost),
                us(share),
                us(self.capacity_ns)
            ))
        } else if mine + cost > share {
            Some(format!(
                "this credential's sessions take {:.0} µs of the servo thread a tick; this one's {:.0} µs more would pass the share of one credential ({:.0} µs): end one first",
                us(mine),
                us(cost),
                us(share)
            ))
        } else if used + cost > self.capacity_ns {
            Some(format!(
                "the servo thread is busy: its sessions take {:.0} of the {:.0} µs budget a tick, and this one would need {:.0} µs; try again later or with fewer plant substeps",
                us(used),
                us(self.capacity_ns),
                us(cost)
            ))
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MODEL: CostModel = CostModel { base_ns: 5_000.0, per_substep_ns: 500.0, task_ns: 20_000.0 };

    #[test]
    fn a_sessions_cost_grows_with_its_simulated_plant_substeps_only() {
        let mut sc =
            crate::catalog::load_teleop("umif-assist", &[], &|_| Err(std::io::ErrorKind::NotFound.into())).unwrap();
        sc.run.plant_substeps = 1;
        assert_eq!(MODEL.teleop(&sc), 5_500.0);
        sc.run.plant_substeps = 1000;
        assert_eq!(MODEL.teleop(&sc), 505_000.0);
        sc.slave.driver = Some("arm0".into());
        assert_eq!(MODEL.teleop(&sc), 5_000.0, "a driven slave has no plant here");
    }

    #[test]
    fn the_budget_refuses_past_the_share_of_a_credential_and_past_the_whole() {
        let b = Budget::for_period(1e6, MODEL);
        assert_eq!((b.capacity_ns, b.per_credential), (600_000.0, 0.5));
        assert!(b.refusal(305_000.0, 0.0, 0.0).unwrap().contains("more than one credential's share"));
        assert_eq!(b.refusal(250_000.0, 0.0, 0.0), None);
        assert!(b.refusal(100_000.0, 250_000.0, 250_000.0).unwrap().contains("end one first"));
        assert!(b.refusal(100_000.0, 550_000.0, 0.0).unwrap().contains("the servo thread is busy"));
        assert_eq!(b.refusal(50_000.0, 550_000.0, 0.0), None, "it fits exactly");
    }

    #[test]
    fn a_running_session_may_take_a_few_times_its_estimate_never_more_than_a_credentials_share() {
        let b = Budget::for_period(1e6, MODEL);
        assert_eq!(b.running_limit(5_500.0), 55_500.0, "a cheap session: 50 µs of slack");
        assert_eq!(b.running_limit(40_000.0), 160_000.0, "four times its estimate");
        assert_eq!(b.running_limit(250_000.0), 300_000.0, "capped at one credential's share");
    }
}
