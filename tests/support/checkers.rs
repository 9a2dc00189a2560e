//! Transitional path, removed at integration: the test support moved to `tests/it/support/checkers.rs` (one
//! integration binary); this forwards to it for test files still included with `#[path]`.

#[path = "../it/support/checkers.rs"]
mod inner;
#[allow(unused_imports)]
pub use inner::*;
