//! Scenes of s2sim: the deterministic synthetic scene generator ([`synthetic`], the shipped `scenes/*.json`).

pub mod synthetic;

pub mod av2;
pub mod commonroad;
pub mod mcap_io;
pub mod navsim;
pub mod openscene;
pub mod realmap;
