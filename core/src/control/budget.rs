//! The servo threads' compute budget. A session runs on one servo thread beside that thread's
//! others, so a session whose tick is dear (a scenario may ask for up to 1000 plant substeps a
//! tick) takes time from every other there. Admission therefore estimates a session's work per
//! tick from its scenario and a [`CostModel`] the server measured on its own machine at start,
//! places it on the least loaded thread ([`Budget::place`]), and refuses a session that would
//! push that thread's sum past its budget, or its credential's sessions past their share of
//! all threads: no user can take a servo thread from another.

use crate::sim::scenario::Scenario;

/// What a tick costs on this machine (ns), as the server measured it at start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostModel {
    /// A teleoperation session's tick without its plant: the law, the watchdog, the
    /// bookkeeping.
    pub base_ns: f64,
    /// One substep of a simulated slave's plant.
    pub per_substep_ns: f64,
    /// A slave-side task's tick, per kind in [`TASK_KINDS`](crate::task::TASK_KINDS) order
    /// (each kind's first built-in, measured).
    pub task_ns: [f64; crate::task::TASK_KIND_COUNT],
}

impl CostModel {
    /// A task of `sc`'s kind.
    pub fn task(&self, sc: &crate::task::TaskScenario) -> f64 {
        self.task_ns[sc.kind_index()]
    }

    /// The dearest task kind's tick.
    pub fn dearest_task_ns(&self) -> f64 {
        self.task_ns.iter().copied().fold(0.0, f64::max)
    }

    /// A teleoperation session of `sc`: a driven slave (an arm driver, a ROS 2 arm) has no
    /// plant on the servo thread.
    pub fn teleop(&self, sc: &Scenario) -> f64 {
        let driven = sc.slave.driver.is_some() || sc.slave.ros2.is_some();
        let substeps = if driven { 0 } else { sc.run.plant_substeps };
        self.base_ns + substeps as f64 * self.per_substep_ns
    }
}

/// How much of each servo period sessions may take, on each of the servo threads.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Budget {
    /// Work per tick one servo thread's sessions together may take (ns): a share of the
    /// period, the rest left for the loop itself, its sends and the wake-up's jitter.
    pub capacity_ns: f64,
    /// Servo threads, each with `capacity_ns` a tick; a session runs on one of them.
    pub threads: usize,
    /// The part of all threads' capacity one credential's sessions may take together, in
    /// (0, 1].
    pub per_credential: f64,
    pub model: CostModel,
}

impl Budget {
    /// 60 % of the period for one servo thread's sessions, at most half of that for one
    /// credential.
    pub fn for_period(period_ns: f64, model: CostModel) -> Self {
        Self::for_threads(period_ns, 1, model)
    }

    /// 60 % of the period on each of `threads` servo threads (at least one), at most half of
    /// all of them for one credential: with two threads a credential may fill one, never both.
    pub fn for_threads(period_ns: f64, threads: usize, model: CostModel) -> Self {
        Self { capacity_ns: 0.6 * period_ns, threads: threads.max(1), per_credential: 0.5, model }
    }

    /// What one credential's sessions may take together (ns a tick).
    pub fn share_ns(&self) -> f64 {
        self.per_credential * self.capacity_ns * self.threads as f64
    }

    /// The most one session may take: its credential's share, and never more than one thread.
    fn session_cap_ns(&self) -> f64 {
        self.share_ns().min(self.capacity_ns)
    }

    /// The most a running session estimated at `cost` (ns) may take a tick before the servo
    /// thread ends it: four times its estimate or 50 µs more, whichever is more (the estimate
    /// is a model's, and a tick's cost moves with the law's state and the caches), but never
    /// more than one credential's share or one thread. A session near that limit already takes
    /// time the others were promised.
    pub fn running_limit(&self, cost: f64) -> f64 {
        (4.0 * cost).max(cost + 50_000.0).min(self.session_cap_ns())
    }

    /// The servo thread a session costing `cost` (ns) goes to, beside sessions whose costs
    /// on each thread sum to `used[t]` (`mine` of all of them its credential's): the least
    /// loaded thread, which is the one it fits on if it fits on any. `Err`: why it is refused.
    pub fn place(&self, cost: f64, used: &[f64], mine: f64) -> Result<usize, String> {
        let us = |ns: f64| ns / 1e3;
        let share = self.share_ns();
        let (thread, least) = least_loaded(used);
        if cost > self.session_cap_ns() {
            let what = if share < self.capacity_ns { "one credential's share" } else { "one servo thread's budget" };
            Err(format!(
                "this session would need about {:.0} µs of a servo thread a tick, more than {what} ({:.0} µs of the {:.0} µs budget): ask for fewer plant substeps",
                us(cost),
                us(self.session_cap_ns()),
                us(self.capacity_ns * self.threads as f64)
            ))
        } else if mine + cost > share {
            Err(format!(
                "this credential's sessions take {:.0} µs of the servo threads a tick; this one's {:.0} µs more would pass the share of one credential ({:.0} µs): end one first",
                us(mine),
                us(cost),
                us(share)
            ))
        } else if least + cost > self.capacity_ns {
            Err(format!(
                "the servo threads are busy: the least loaded one's sessions take {:.0} of its {:.0} µs budget a tick, and this one would need {:.0} µs; try again later or with fewer plant substeps",
                us(least),
                us(self.capacity_ns),
                us(cost)
            ))
        } else {
            Ok(thread)
        }
    }
}

/// The least of `used` and where it is (the first of equals; thread 0 when there are none).
pub fn least_loaded(used: &[f64]) -> (usize, f64) {
    used.iter().copied().enumerate().fold((0, f64::INFINITY), |best, (i, u)| if u < best.1 { (i, u) } else { best })
}

#[cfg(test)]
mod tests {
    use super::*;

    const MODEL: CostModel =
        CostModel { base_ns: 5_000.0, per_substep_ns: 500.0, task_ns: [20_000.0; crate::task::TASK_KIND_COUNT] };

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
        assert!(b.place(305_000.0, &[0.0], 0.0).unwrap_err().contains("more than one credential's share"));
        assert_eq!(b.place(250_000.0, &[0.0], 0.0), Ok(0));
        assert!(b.place(100_000.0, &[250_000.0], 250_000.0).unwrap_err().contains("end one first"));
        assert!(b.place(100_000.0, &[550_000.0], 0.0).unwrap_err().contains("the servo threads are busy"));
        assert_eq!(b.place(50_000.0, &[550_000.0], 0.0), Ok(0), "it fits exactly");
    }

    #[test]
    fn a_running_session_may_take_a_few_times_its_estimate_never_more_than_a_credentials_share() {
        let b = Budget::for_period(1e6, MODEL);
        assert_eq!(b.running_limit(5_500.0), 55_500.0, "a cheap session: 50 µs of slack");
        assert_eq!(b.running_limit(40_000.0), 160_000.0, "four times its estimate");
        assert_eq!(b.running_limit(250_000.0), 300_000.0, "capped at one credential's share");
    }

    #[test]
    fn with_several_threads_a_session_goes_to_the_least_loaded_and_never_spans_two() {
        let b = Budget::for_threads(1e6, 2, MODEL);
        // Two threads of 600 µs: a credential may take 600 µs in all, a session one thread.
        assert_eq!((b.capacity_ns, b.share_ns()), (600_000.0, 600_000.0));
        assert_eq!(b.place(10_000.0, &[30_000.0, 20_000.0], 0.0), Ok(1));
        assert_eq!(b.place(10_000.0, &[20_000.0, 20_000.0], 0.0), Ok(0), "the first of equals");
        // 500 µs fits on the idle thread only; 700 µs fits on none (more than one thread).
        assert_eq!(b.place(500_000.0, &[200_000.0, 0.0], 0.0), Ok(1));
        assert!(b.place(700_000.0, &[0.0, 0.0], 0.0).unwrap_err().contains("more than one servo thread's budget"));
        // Room is left in all (400 + 400 µs), but on no thread for 450 µs.
        assert!(b.place(450_000.0, &[200_000.0, 200_000.0], 0.0).unwrap_err().contains("the least loaded one"));
        // One credential's 600 µs share spans the threads: its next session is refused
        // although thread 1 has room.
        assert!(b.place(50_000.0, &[550_000.0, 100_000.0], 600_000.0).unwrap_err().contains("end one first"));
        // A session's running limit is capped at one thread.
        assert_eq!(b.running_limit(500_000.0), 600_000.0);
        assert_eq!(Budget::for_threads(1e6, 0, MODEL).threads, 1, "at least one thread");
    }
}
