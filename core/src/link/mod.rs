//! Remote operation across distance: the network between a remote master and the server, and
//! the delay compensation that keeps the channel between them passive.
//!
//! * [`config`]: a scenario's `[link]` table (delay, jitter, loss per direction; the method);
//! * [`line`]: one direction of a simulated network, seeded;
//! * [`energy`]: the energy through a port of the channel, as the passivity observers see it;
//! * [`tdpa`], [`wave`], [`model`]: the time-domain passivity approach, wave variables and a
//!   model-mediated mode, each as a master half (run by the client) and a server half (run in
//!   the served core);
//! * [`port`]: the halves behind one shape each, `none` included;
//! * [`run`]: a headless run across a link, through the served core.

pub mod config;
pub mod energy;
pub mod line;
pub mod model;
pub mod port;
pub mod run;
pub mod tdpa;
pub mod wave;

pub use config::{Compensation, Direction, LinkConfig};
pub use energy::PortEnergy;
pub use port::{MasterNow, MasterPort, PortReport, ServerPort};
pub use run::LinkSummary;
