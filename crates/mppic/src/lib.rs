//! The `mppic` driver: running a case with progress and a closing summary
//! ([`run`]), and the recorded output it writes.

pub mod checkpoint;
pub mod output;
pub mod run;
