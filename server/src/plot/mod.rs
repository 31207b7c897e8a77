//! Figures from recordings (to be filled: see the plot task).
