//! The web console's static assets, embedded at compile time so the server needs no web root.
