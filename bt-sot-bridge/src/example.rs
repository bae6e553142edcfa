//! The paper example (in progress).
