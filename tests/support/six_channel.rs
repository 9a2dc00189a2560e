//! Transitional path, removed at integration: the test support moved to `tests/it/support/six_channel.rs` (one
//! integration binary); this forwards to it for test files still included with `#[path]`.

#[path = "../it/support/six_channel.rs"]
mod inner;
#[allow(unused_imports)]
pub use inner::*;
