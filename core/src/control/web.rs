//! What the server's web page may ask of the control plane (`serve --http`): a login with a
//! typed secret, the session list, a reconfiguration. A page cannot answer the control
//! channel's challenge (Argon2id is not in a browser), so it sends the secret over its TLS or
//! loopback connection and the server checks it against the same verifier; the rest is the
//! control channel's rules: the same credentials and roles, the same back-off of failures per
//! address and per id, the same list, the same reconfiguration path and its refusals.
//!
//! A login is two steps, so that the Argon2id between them runs off the plane's lock:
//! [`ControlPlane::login_verifier`] (throttled, a decoy for an unknown id) and
//! [`ControlPlane::login_checked`] (the outcome counted and throttled, the role told only on
//! success).

use super::effect::{Effect, SessionId};
use super::plane::*;
use super::requests::NOT_VALID;
use super::throttle::addr_key;
use crate::credential::{Role, MAX_ID};
use std::net::IpAddr;
use teleop_protocol::control::SessionInfo;
use teleop_protocol::handshake::Verifier;

impl ControlPlane {
    /// The verifier a page's login for `id` from `ip` is checked against — a decoy's for an id
    /// the server does not know, so the time taken tells nothing — unless failed proofs from
    /// the address or for the id have locked them out (`Err`: what to tell the page).
    pub fn login_verifier(&mut self, ip: IpAddr, id: &str, now_ns: u64) -> Result<Verifier, String> {
        self.now_ns = self.now_ns.max(now_ns);
        if id.is_empty() || id.len() > MAX_ID {
            return Err(format!("a credential id has 1 to {MAX_ID} bytes"));
        }
        let addr = addr_key(ip.to_canonical());
        let wait = [self.throttle_addr.check(&addr, self.now_ns), self.throttle_id.check(&id.to_string(), self.now_ns)]
            .into_iter()
            .filter_map(Result::err)
            .max();
        if let Some(ns) = wait {
            self.auth.throttled += 1;
            return Err(format!(
                "too many failed logins from this address or for this credential; try again in {} s",
                ns.div_ceil(1_000_000_000)
            ));
        }
        self.auth.challenged += 1;
        // Counted as failed until it succeeds: logins racing from one address (each waiting for
        // its Argon2id off the lock) meet the back-off as sequential ones do.
        self.throttle_addr.failed(&addr, self.now_ns);
        self.throttle_id.failed(&id.to_string(), self.now_ns);
        Ok(match self.cfg.credentials.iter().find(|c| c.id == id) {
            Some(c) => c.verifier.clone(),
            None => Verifier::decoy(&self.decoy_secret, id),
        })
    }

    /// What came of checking a login's secret: the credential's role if `accepted` (the
    /// failure [`login_verifier`](Self::login_verifier) counted forgiven), or the refusal (the
    /// same for a wrong secret and an unknown id; its failure stays counted against the
    /// address and the id, as a failed proof's is).
    pub fn login_checked(&mut self, ip: IpAddr, id: &str, accepted: bool, now_ns: u64) -> Result<Role, String> {
        self.now_ns = self.now_ns.max(now_ns);
        let addr = addr_key(ip.to_canonical());
        let known = self.cfg.credentials.iter().find(|c| c.id == id).map(|c| c.role);
        match known.filter(|_| accepted) {
            Some(role) => {
                self.throttle_addr.succeeded(&addr);
                self.throttle_id.succeeded(&id.to_string());
                self.auth.accepted += 1;
                Ok(role)
            }
            None => {
                self.auth.failed += 1;
                Err(NOT_VALID.into())
            }
        }
    }

    /// The sessions credential `id` of `role` may observe, as `list` answers it (without the
    /// ticks, round trips and errors the shell adds), by id.
    pub fn list_for(&self, id: &str, role: Role) -> Vec<SessionInfo> {
        self.visible(id, role)
    }

    /// Whether credential `id` of `role` may reconfigure `session` (its own; anyone's for a
    /// trainer; never an observer): what a page shows controls for.
    pub fn may_reconfigure_as(&self, id: &str, role: Role, session: SessionId) -> bool {
        role.may_reconfigure(self.sessions.get(&session).is_some_and(|s| s.owned_by(id)))
    }

    /// A page's reconfiguration of `session` by credential `id` of `role`: the control
    /// channel's rules (a refusal counted as forbidden) and path; the outcome comes as an
    /// [`Effect::Answer`] for `request` (the tick it took effect at, or why not).
    pub fn reconfigure_as(&mut self, request: u64, session: SessionId, set: &[String], id: &str, role: Role) {
        let own = self.sessions.get(&session).is_some_and(|s| s.owned_by(id));
        let refusal = if !role.may_reconfigure(own) {
            self.auth.forbidden += 1;
            Some(match role {
                Role::Observer => format!("credential {id:?} (observer) may not reconfigure a session"),
                _ => format!("credential {id:?} ({role}) may reconfigure only its own sessions"),
            })
        } else if !self.sessions.contains_key(&session) {
            Some("no such session".into())
        } else {
            let by = (!own).then(|| format!("{role} {id}"));
            self.reconfigure(Origin::Request(request), session, set, by.as_deref()).err().map(|r| refusal_text(&r))
        };
        if let Some(why) = refusal {
            self.effects.push_back(Effect::Answer { request, result: Err(why) });
        }
    }
}
