//! # bt-sot-bridge
//!
//! Behaviour trees (bt-core) that configure a Stack-of-Tasks controller (sot-core), and the
//! `sotbt` command line.
//!
//! **Status:** the control-cycle benchmark and `sotbt solve`/`sotbt bench` exist; the paper's
//! SoT nodes and the two-rate runner are tracked in their own issue.

pub mod bench;
