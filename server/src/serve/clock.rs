//! The servo thread's clock: CLOCK_MONOTONIC nanoseconds and sleeping until an absolute
//! deadline (clock_nanosleep with TIMER_ABSTIME), so that ticks do not drift by the sum of the
//! work and wake-up latencies as a relative sleep would.

/// Nanoseconds on CLOCK_MONOTONIC.
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (returns at once if it has).
pub fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: a valid absolute timespec; a null remainder is allowed with TIMER_ABSTIME.
        let rc =
            unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// Sleeps until `spin_ns` before the deadline, then spins on the clock to it: wake-up latency
/// (tens of µs on a virtual machine, more under load) is absorbed by the spin instead of making
/// the tick late, at the price of a busy core for `spin_ns` per period. With `spin_ns = 0`,
/// a plain [`sleep_until`].
pub fn sleep_then_spin_until(deadline_ns: u64, spin_ns: u64) {
    if spin_ns == 0 {
        return sleep_until(deadline_ns);
    }
    let wake = deadline_ns.saturating_sub(spin_ns);
    if now_ns() < wake {
        sleep_until(wake);
    }
    while now_ns() < deadline_ns {
        std::hint::spin_loop();
    }
}

/// Tries to make the calling thread real-time: SCHED_FIFO at `priority`, pinned to `cpu`, and
/// all memory locked. Returns what was refused, for the caller to log; the thread carries on
/// either way (an unprivileged run simply has more jitter).
pub fn try_realtime(priority: i32, cpu: Option<usize>) -> Vec<String> {
    let mut refused = Vec::new();
    // SAFETY: plain syscalls on the calling thread with arguments we own.
    unsafe {
        let param = libc::sched_param { sched_priority: priority };
        if libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) != 0 {
            refused.push(format!("SCHED_FIFO priority {priority}"));
        }
        if let Some(cpu) = cpu {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                refused.push(format!("CPU affinity to core {cpu}"));
            }
        }
        if libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) != 0 {
            refused.push("mlockall".to_string());
        }
    }
    refused
}

/// The CPUs this process may run on (its affinity mask), in order; empty if it cannot be read.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: sched_getaffinity of this thread into a cpu_set_t we own.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Vec::new();
        }
        (0..libc::CPU_SETSIZE as usize).filter(|&c| libc::CPU_ISSET(c, &set)).collect()
    }
}

/// Asks for a large socket receive buffer (`bytes`), forcing past `rmem_max` when privileged:
/// at 32 × 1 kHz a default-sized UDP buffer overflows whenever the receiving thread is
/// descheduled for a few milliseconds. Returns the size the kernel granted.
pub fn grow_receive_buffer(fd: std::os::fd::RawFd, bytes: i32) -> i32 {
    let set = |opt: libc::c_int| {
        // SAFETY: setsockopt on a socket we own with a valid int option value.
        unsafe {
            libc::setsockopt(
                fd,
                libc::SOL_SOCKET,
                opt,
                (&bytes as *const i32).cast(),
                std::mem::size_of::<i32>() as libc::socklen_t,
            )
        }
    };
    if set(libc::SO_RCVBUFFORCE) != 0 {
        set(libc::SO_RCVBUF);
    }
    let mut got: i32 = 0;
    let mut len = std::mem::size_of::<i32>() as libc::socklen_t;
    // SAFETY: getsockopt into an int we own.
    unsafe { libc::getsockopt(fd, libc::SOL_SOCKET, libc::SO_RCVBUF, (&mut got as *mut i32).cast(), &mut len) };
    got
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cpus_allowed_are_as_many_as_the_parallelism_std_sees() {
        let cpus = allowed_cpus();
        let n = std::thread::available_parallelism().map_or(1, |n| n.get());
        // std also honours cgroup quotas, which can only make it fewer.
        assert!(!cpus.is_empty() && n <= cpus.len(), "{cpus:?} vs {n}");
        assert!(cpus.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn sleeps_until_an_absolute_deadline() {
        let start = now_ns();
        sleep_until(start + 2_000_000);
        assert!(now_ns() >= start + 2_000_000, "woke before the deadline");
        let t = now_ns();
        sleep_until(t - 1);
        sleep_until(0);
    }
}
