//! Session events: what changed between two consecutive ticks of a served session, named for
//! the client's control channel (`ServerMsg::Event`) and for the recording (`/teleop/event`).
//! Pure: the send thread feeds it the flags of each tick in order.
//!
//! | event | when |
//! |---|---|
//! | `safe_state` | the watchdog fired: no master input for its timeout; the master force ramps to zero, the slave holds |
//! | `master_back` | master input again after the watchdog fired; the slave re-synchronises to the master |
//! | `resumed` | slave and master met again; the law restarted |
//! | `assist` | the assist (γ) switched; detail `on` or `off` |
//! | `driver_lost` | an arm driver (the slave) sent no measurement for the watchdog timeout (or none yet); the safe state |
//! | `driver_back` | its measurements again; the slave re-synchronises to the master |
//! | `deadman_released` | the operator released the dead-man switch; the safe state |
//! | `deadman_pressed` | the operator is back; the slave re-synchronises to the master |
//! | `clutch_pressed` | the master moves without the slave; the slave holds |
//! | `clutch_released` | re-indexed: the master's position is the new origin; the law restarted |
//! | `no_force` | the master renders no force (a position-only device); detail `on` or `off` |
//!
//! The network shell adds `reconfigured` (detail: the settings), `connection_lost`,
//! `reattached`, `observer` (an observer subscribed), `failed` (the servo thread stopped the
//! session: its law diverged or the arm went singular) and `ended`.

use crate::remote::RemoteTick;

pub const SAFE_STATE: &str = "safe_state";
pub const MASTER_BACK: &str = "master_back";
pub const RESUMED: &str = "resumed";
pub const ASSIST: &str = "assist";
pub const DRIVER_LOST: &str = "driver_lost";
pub const DRIVER_BACK: &str = "driver_back";
pub const DEADMAN_RELEASED: &str = "deadman_released";
pub const DEADMAN_PRESSED: &str = "deadman_pressed";
pub const CLUTCH_PRESSED: &str = "clutch_pressed";
pub const CLUTCH_RELEASED: &str = "clutch_released";
pub const NO_FORCE: &str = "no_force";
pub const RECONFIGURED: &str = "reconfigured";
pub const CONNECTION_LOST: &str = "connection_lost";
pub const REATTACHED: &str = "reattached";
pub const OBSERVER: &str = "observer";
pub const FAILED: &str = "failed";
pub const STARTED: &str = "started";
pub const PAUSED: &str = "paused";
pub const COMPLETED: &str = "completed";
pub const FINISHED: &str = "finished";
pub const ENDED: &str = "ended";

/// The per-tick flags events are derived from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Flags {
    pub assist: bool,
    pub watchdog: bool,
    pub safe_state: bool,
    /// A driven slave's driver is silent past the watchdog timeout.
    pub slave_lost: bool,
    pub deadman_released: bool,
    pub clutched: bool,
    pub force_not_rendered: bool,
}

impl Flags {
    pub fn of(t: &RemoteTick) -> Self {
        Self {
            assist: t.assist,
            watchdog: t.watchdog,
            safe_state: t.safe_state,
            slave_lost: t.slave_lost,
            deadman_released: t.deadman_released,
            clutched: t.clutched,
            force_not_rendered: t.force_not_rendered,
        }
    }
}

/// The events between a tick with flags `prev` and the next one with `now`, in the order they
/// happened, as (name, detail).
pub fn changes(prev: Flags, now: Flags) -> impl Iterator<Item = (&'static str, &'static str)> {
    let lost = (!prev.slave_lost && now.slave_lost)
        .then_some((DRIVER_LOST, "no arm-driver measurement for the watchdog timeout"));
    let why = if now.watchdog {
        "no master input for the watchdog timeout"
    } else if now.deadman_released {
        "the dead-man switch is released"
    } else {
        "the arm driver is silent"
    };
    let released = (!prev.deadman_released && now.deadman_released)
        .then_some((DEADMAN_RELEASED, "the operator released the dead-man switch"));
    let safe = (!prev.safe_state && now.safe_state).then_some((SAFE_STATE, why));
    let pressed = (prev.deadman_released && !now.deadman_released)
        .then_some((DEADMAN_PRESSED, "operator present again; re-synchronising the slave to the master"));
    let clutch = (!prev.clutched && now.clutched).then_some((CLUTCH_PRESSED, "the master moves without the slave"));
    let unclutch = (prev.clutched && !now.clutched)
        .then_some((CLUTCH_RELEASED, "re-indexed: the master's position is the new origin"));
    let back = (prev.watchdog && !now.watchdog).then_some((MASTER_BACK, "re-synchronising the slave to the master"));
    let driver_back = (prev.slave_lost && !now.slave_lost).then_some((DRIVER_BACK, "arm-driver measurements again"));
    let resumed = (prev.safe_state && !now.safe_state).then_some((RESUMED, "the law restarted"));
    let assist = (prev.assist != now.assist).then_some((ASSIST, if now.assist { "on" } else { "off" }));
    let no_force = (prev.force_not_rendered != now.force_not_rendered)
        .then_some((NO_FORCE, if now.force_not_rendered { "on" } else { "off" }));
    [no_force, released, lost, safe, back, pressed, driver_back, unclutch, resumed, clutch, assist]
        .into_iter()
        .flatten()
}

/// A task session's events between two ticks: `completed` (its goal reached — the grasp's stop
/// rule fired) and `finished` (the run is over). (`started` and `paused` come from the
/// supervisor's own requests.)
pub fn task_changes(
    prev: teleop_protocol::TaskState,
    now: teleop_protocol::TaskState,
) -> impl Iterator<Item = (&'static str, &'static str)> {
    let completed = (!prev.completed && now.completed).then_some((COMPLETED, "the task reached its goal"));
    let finished = (!prev.finished && now.finished).then_some((FINISHED, "the run is over"));
    [completed, finished].into_iter().flatten()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(assist: bool, watchdog: bool, safe_state: bool) -> Flags {
        Flags { assist, watchdog, safe_state, ..Default::default() }
    }

    #[test]
    fn a_silent_driver_reads_as_driver_lost_safe_state_driver_back_resumed() {
        let run = f(true, false, false);
        let lost = Flags { safe_state: true, slave_lost: true, ..run };
        let resync = Flags { safe_state: true, ..run };
        let all = |a, b| changes(a, b).collect::<Vec<_>>();
        assert_eq!(
            all(run, lost),
            [
                (DRIVER_LOST, "no arm-driver measurement for the watchdog timeout"),
                (SAFE_STATE, "the arm driver is silent")
            ]
        );
        assert_eq!(all(lost, resync), [(DRIVER_BACK, "arm-driver measurements again")]);
        assert_eq!(all(resync, run).len(), 1);
    }

    #[test]
    fn a_watchdog_episode_reads_as_safe_state_master_back_resumed() {
        let run = f(true, false, false);
        let tripped = f(true, true, true);
        let resync = f(true, false, true);
        let names = |a, b| changes(a, b).map(|(n, _)| n).collect::<Vec<_>>();
        assert_eq!(names(run, run), Vec::<&str>::new(), "steady running is silent");
        assert_eq!(names(run, tripped), [SAFE_STATE]);
        assert_eq!(names(tripped, tripped), Vec::<&str>::new());
        assert_eq!(names(tripped, resync), [MASTER_BACK]);
        assert_eq!(names(resync, run), [RESUMED]);
        // A master back and caught up within one tick gives both, in order.
        assert_eq!(names(tripped, run), [MASTER_BACK, RESUMED]);
    }

    #[test]
    fn assist_switches_carry_their_direction() {
        assert_eq!(changes(f(true, false, false), f(false, false, false)).collect::<Vec<_>>(), [(ASSIST, "off")]);
        assert_eq!(changes(f(false, false, false), f(true, false, false)).collect::<Vec<_>>(), [(ASSIST, "on")]);
    }

    #[test]
    fn a_dead_man_and_a_clutch_episode_read_each_way() {
        let run = f(true, false, false);
        let released = Flags { safe_state: true, deadman_released: true, ..run };
        let resync = Flags { safe_state: true, ..run };
        let all = |a, b| changes(a, b).collect::<Vec<_>>();
        assert_eq!(
            all(run, released),
            [
                (DEADMAN_RELEASED, "the operator released the dead-man switch"),
                (SAFE_STATE, "the dead-man switch is released")
            ]
        );
        let names = |a, b| changes(a, b).map(|(n, _)| n).collect::<Vec<_>>();
        assert_eq!(names(released, resync), [DEADMAN_PRESSED]);
        assert_eq!(names(resync, run), [RESUMED]);
        let clutched = Flags { clutched: true, ..run };
        assert_eq!(names(run, clutched), [CLUTCH_PRESSED]);
        assert_eq!(names(clutched, clutched), Vec::<&str>::new());
        assert_eq!(names(clutched, run), [CLUTCH_RELEASED]);
        let position_only = Flags { force_not_rendered: true, ..run };
        assert_eq!(all(run, position_only), [(NO_FORCE, "on")]);
        assert_eq!(all(position_only, run), [(NO_FORCE, "off")]);
    }
}
