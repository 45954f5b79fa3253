//! mppic-particles (under construction).
