//! Telling an error whole: its message and the messages of the errors under it.

use std::error::Error;
use std::fmt;

/// An error and its [`source`](Error::source) chain, joined by ": " (`a: b: c`), as the binary
/// prints errors; for the places the library tells one itself (a log line, a refusal, the
/// reason inside another error's message).
pub struct Chain<'a>(pub &'a (dyn Error + 'a));

impl fmt::Display for Chain<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)?;
        let mut next = self.0.source();
        while let Some(e) = next {
            write!(f, ": {e}")?;
            next = e.source();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::Chain;

    #[derive(Debug, thiserror::Error)]
    #[error("writing tick 3 to out.mcap")]
    struct Outer(#[source] std::io::Error);

    #[test]
    fn every_message_of_the_chain_once_in_order() {
        let e = Outer(std::io::Error::other("disk full"));
        assert_eq!(Chain(&e).to_string(), "writing tick 3 to out.mcap: disk full");
        assert_eq!(Chain(&std::io::Error::other("alone")).to_string(), "alone");
    }
}
