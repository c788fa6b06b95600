//! What the `femor` command line and the `femor-bench` harness share at the application
//! edge: the allocator ([`alloc`]), process start-up ([`startup`]: allocator settings,
//! logging, whether to initialize MPI), small helpers for memory figures, JSON output and
//! atomic writes ([`util`]), the SVG/PNG charts of the reports ([`plot`]) and mode shapes
//! drawn on a body's surface ([`mode_plot`]).
//!
//! ```
//! assert_eq!(femor_cli::util::fmt_bytes(3 << 30), "3.00 GiB");
//! ```

pub mod alloc;
pub mod mode_plot;
pub mod plot;
pub mod startup;
pub mod util;
