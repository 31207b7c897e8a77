//! Back-off for failed proofs, per address and per credential id: a few failures are free
//! (a mistyped secret), then each further one locks the key out for twice as long as the one
//! before, up to a ceiling; a success, or a long enough quiet, forgives. Time is passed in.
//!
//! The table is bounded: an attacker spraying addresses (or ids) cannot grow it past
//! [`ThrottleConfig::capacity`]; when it is full, keys that are not locked out are forgotten
//! first, and beyond that a new key is not tracked (its address is still one of few per /64
//! for IPv6, see [`addr_key`]).

use std::collections::HashMap;
use std::net::IpAddr;

/// How failures are forgiven and punished.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThrottleConfig {
    /// Failures that cost nothing, per key.
    pub free: u32,
    /// The lock-out after the first failure beyond the free ones (ns); doubled with each.
    pub base_ns: u64,
    /// The longest lock-out (ns).
    pub max_ns: u64,
    /// A key quiet this long (ns) starts afresh.
    pub forget_ns: u64,
    /// Keys tracked at most.
    pub capacity: usize,
}

impl ThrottleConfig {
    /// Per address: 5 free failures, then 1 s, 2 s, 4 s … up to 60 s; forgotten after 15 min.
    pub const ADDRESS: ThrottleConfig = ThrottleConfig {
        free: 5,
        base_ns: 1_000_000_000,
        max_ns: 60_000_000_000,
        forget_ns: 900_000_000_000,
        capacity: 65_536,
    };
    /// Per credential id: 20 free failures (many addresses may share one id), then as for an
    /// address. A lock-out here locks the legitimate user out too, for at most a minute at a
    /// time: the price of stopping a distributed guesser.
    pub const CREDENTIAL: ThrottleConfig = ThrottleConfig { free: 20, ..Self::ADDRESS };
}

#[derive(Clone, Copy, Debug)]
struct Entry {
    failures: u32,
    locked_until: u64,
    last: u64,
}

/// One table of keys (addresses, or ids).
#[derive(Debug)]
pub struct Throttle<K> {
    cfg: ThrottleConfig,
    entries: HashMap<K, Entry>,
}

impl<K: std::hash::Hash + Eq + Clone> Throttle<K> {
    pub fn new(cfg: ThrottleConfig) -> Self {
        Self { cfg, entries: HashMap::new() }
    }

    /// `Err(ns)`: `key` is locked out for that much longer.
    pub fn check(&self, key: &K, now: u64) -> Result<(), u64> {
        match self.entries.get(key) {
            Some(e) if e.locked_until > now => Err(e.locked_until - now),
            _ => Ok(()),
        }
    }

    /// A failed proof for `key` at `now`.
    pub fn failed(&mut self, key: &K, now: u64) {
        let cfg = self.cfg;
        if !self.entries.contains_key(key) && self.entries.len() >= cfg.capacity {
            self.entries.retain(|_, e| e.locked_until > now && now.saturating_sub(e.last) < cfg.forget_ns);
            if self.entries.len() >= cfg.capacity {
                return;
            }
        }
        let e = self.entries.entry(key.clone()).or_insert(Entry { failures: 0, locked_until: 0, last: now });
        if now.saturating_sub(e.last) >= cfg.forget_ns {
            e.failures = 0;
        }
        e.failures = e.failures.saturating_add(1);
        e.last = now;
        if e.failures > cfg.free {
            let doublings = (e.failures - cfg.free - 1).min(40);
            let lock = cfg.base_ns.saturating_mul(1u64 << doublings).min(cfg.max_ns);
            e.locked_until = now.saturating_add(lock);
        }
    }

    /// A proof for `key` was accepted: its failures are forgiven.
    pub fn succeeded(&mut self, key: &K) {
        self.entries.remove(key);
    }

    /// Keys tracked.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

/// An address as the throttle counts it: an IPv4 address, or an IPv6 address's /64 (one
/// subscriber's whole allocation, which an attacker could otherwise walk through).
pub fn addr_key(ip: IpAddr) -> IpAddr {
    match ip.to_canonical() {
        IpAddr::V6(v6) => {
            let s = v6.segments();
            IpAddr::V6(std::net::Ipv6Addr::new(s[0], s[1], s[2], s[3], 0, 0, 0, 0))
        }
        v4 => v4,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn free_failures_then_doubling_lock_outs_up_to_the_ceiling_and_a_success_forgives() {
        let mut t = Throttle::new(ThrottleConfig::ADDRESS);
        for i in 0..5 {
            t.failed(&"a", i);
            assert_eq!(t.check(&"a", i), Ok(()), "failure {} is free", i + 1);
        }
        t.failed(&"a", 10);
        assert_eq!(t.check(&"a", 10), Err(S), "the sixth locks for 1 s");
        assert_eq!(t.check(&"a", 10 + S), Ok(()), "and no longer");
        let mut locks = Vec::new();
        for k in 0..8 {
            let now = 100 * S * (k + 1);
            t.failed(&"a", now);
            locks.push(t.check(&"a", now).unwrap_err() / S);
        }
        assert_eq!(locks, [2, 4, 8, 16, 32, 60, 60, 60], "doubling to the 60 s ceiling");
        assert_eq!(t.check(&"b", 0), Ok(()), "other keys are not affected");
        t.succeeded(&"a");
        assert_eq!(t.check(&"a", 900 * S), Ok(()));
        t.failed(&"a", 900 * S);
        assert_eq!(t.check(&"a", 900 * S), Ok(()), "forgiven: free failures again");
    }

    #[test]
    fn a_quiet_key_starts_afresh() {
        let mut t = Throttle::new(ThrottleConfig::ADDRESS);
        for i in 0..6 {
            t.failed(&"a", i);
        }
        assert!(t.check(&"a", 6).is_err());
        t.failed(&"a", 6 + ThrottleConfig::ADDRESS.forget_ns);
        assert_eq!(t.check(&"a", 6 + ThrottleConfig::ADDRESS.forget_ns), Ok(()), "one failure after 15 quiet minutes");
    }

    #[test]
    fn the_table_is_bounded_and_keeps_the_keys_locked_out() {
        let cfg = ThrottleConfig { capacity: 100, free: 0, ..ThrottleConfig::ADDRESS };
        let mut t = Throttle::new(cfg);
        t.failed(&0u32, 0);
        for k in 1..10_000u32 {
            t.failed(&k, 2 * S * k as u64);
            assert!(t.len() <= 100);
        }
        assert_eq!(t.check(&9_999, 2 * S * 9_999), Err(S), "the newest key is tracked");
    }

    #[test]
    fn ipv6_counts_by_its_64_and_mapped_ipv4_as_ipv4() {
        let a: IpAddr = "2001:db8:1:2:aaaa::1".parse().unwrap();
        let b: IpAddr = "2001:db8:1:2:bbbb::9".parse().unwrap();
        assert_eq!(addr_key(a), addr_key(b));
        assert_ne!(addr_key(a), addr_key("2001:db8:1:3::1".parse().unwrap()));
        assert_eq!(addr_key("::ffff:10.0.0.1".parse().unwrap()), "10.0.0.1".parse::<IpAddr>().unwrap());
    }
}
