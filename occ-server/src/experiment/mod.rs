//! The latency experiment: direct teleoperation against autonomous skills across injected delay
//! (issue 7). `report` is the output contract and the table of runs, `plot` draws the SVG figures,
//! `progress` the terminal bar, `recording` the MCAP of one run.

pub mod plot;
pub mod progress;
pub mod recording;
pub mod report;
pub mod simlink;
