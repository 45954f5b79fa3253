//! mppic-interp (under construction).
