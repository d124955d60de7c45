//! evox's one integration-test binary (one link instead of one per file).

mod bad_input;
mod model;
mod common;
mod faults;
mod formats;
mod fuzz_corpus;
mod layers;
mod libcaer;
mod output;
mod pipeline;
mod real_evk4;
mod sim;
mod transport;
