//! The operation control centre as a library, so the binary stays thin and the end-to-end tests can
//! start every part of it in-process.

pub mod experiment;
