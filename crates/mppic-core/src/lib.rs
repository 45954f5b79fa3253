//! mppic-core (under construction).
