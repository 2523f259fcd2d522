//! plantlab-tests: the end-to-end tests (in `tests/`) and the test runner `cargo xtask test`
//! (in `src/bin/xtask.rs`), which installs what the tests need and runs all of them.
