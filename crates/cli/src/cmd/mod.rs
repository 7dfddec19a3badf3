//! One module per subcommand; each has its `Args` and a `run`.

pub mod bench;
pub mod demo;
pub mod devices;
pub mod mesh;
pub mod run;
pub mod simulate;
pub mod view;
