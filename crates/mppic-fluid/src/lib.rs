//! mppic-fluid (under construction).
