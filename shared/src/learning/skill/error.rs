//! The error of learning, loading and executing skills.

use super::format::{SKILL_FORMAT, SKILL_VERSION};
use crate::learning::demo::DemoError;
use crate::learning::gmm::GmmError;
use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Error)]
pub enum LearnError {
    #[error("{0}")]
    Demo(#[from] DemoError),
    #[error("GMM fit failed: {0}")]
    Gmm(#[from] GmmError),
    #[error("cannot leave out demonstrations: {0}")]
    Exclude(String),
    #[error("bad parameters: {0}")]
    Params(String),
    #[error("malformed skill JSON: {0}")]
    Json(String),
    #[error("not a skill file: format {found:?} (expected {SKILL_FORMAT:?})")]
    Format { found: String },
    #[error("unsupported skill format version {found} (this build reads {SKILL_VERSION})")]
    Version { found: u32 },
    #[error("invalid skill: {0}")]
    Invalid(String),
}
