//! Behaviour trees that configure a Stack-of-Tasks controller.
pub mod bench;
