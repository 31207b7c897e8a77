//! MCAP recording of sessions (to be filled: see the recorder task).
