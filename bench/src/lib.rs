//! Benchmarks of lp3 against its peers; see benches/.
