//! The fencing token of a standby OCC pair: which OCC a vehicle obeys.
//!
//! Every command an OCC sends while it is active in a standby pair carries its [`Fence`] inside the
//! signed message (so the vehicle's key authenticates it). The vehicle's gate keeps the highest
//! fence it accepted and refuses every command with a lower one (`rejected_fenced`), and its status
//! says which fence it obeys (`Status::obeys`). A term is claimed only as one more than the
//! highest term its claimer has seen, and fences compare by term, then by OCC id, so no two OCCs
//! ever hold the same fence: the commands a vehicle executes come from one OCC at a time, and once
//! it has obeyed a newer OCC it never obeys an older one again (docs/protocol.md, "Standby OCC").
//! A command without a fence (a single OCC) is older than any fence.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Fence {
    /// Increases by one at every takeover.
    pub term: u64,
    /// The OCC that claimed this term (its `--occ-id`).
    pub occ: String,
}

impl Fence {
    pub fn new(term: u64, occ: &str) -> Self {
        Self {
            term,
            occ: occ.to_string(),
        }
    }
}

impl Ord for Fence {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.term
            .cmp(&other.term)
            .then_with(|| self.occ.cmp(&other.occ))
    }
}

impl PartialOrd for Fence {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl std::fmt::Display for Fence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} term {}", self.occ, self.term)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fences_order_by_term_then_occ_and_none_is_oldest() {
        let a1 = Fence::new(1, "occ-a");
        let b1 = Fence::new(1, "occ-b");
        let a2 = Fence::new(2, "occ-a");
        assert!(a1 < b1 && b1 < a2);
        assert!(None < Some(a1.clone()));
        assert_eq!(a2.to_string(), "occ-a term 2");
    }
}
