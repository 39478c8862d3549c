//! What crosses the network (docs/protocol.md): the versioned messages and their authentication,
//! every zenoh key, the link model, and zenoh configuration text.

pub mod keys;
pub mod link;
pub mod netcfg;
pub mod protocol;
