//! Learning from demonstration (docs/learning.md): demonstrations, their alignment, GMM (EM, BIC),
//! GMR, the extended position DMP and the unit-quaternion DMP, UDMP skills and the [12] baseline,
//! seeded sample sets.

pub mod align;
pub mod demo;
pub mod dmp;
pub mod gmm;
pub mod gmr;
pub mod outliers;
pub mod qdmp;
pub mod sample;
pub mod skill;
