//! Nothing but a home for the criterion benchmarks in `simulate.rs`
//! (`cargo bench -p pneuhyd-benches`); the comparison with SUNDIALS CVODE is `cvode/run.sh`.
