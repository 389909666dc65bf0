//! Built-in procedural scenes (in progress).
