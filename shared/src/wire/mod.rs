//! What crosses the network (docs/protocol.md): the versioned messages and their authentication,
//! every zenoh key, the ROS 2 messages of rmw_zenoh, the link model, and zenoh configuration text.

pub mod keys;
pub mod link;
pub mod netcfg;
pub mod protocol;
pub mod ros2;
