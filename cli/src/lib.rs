//! The library half of the `fluidrec` command line tool: output formats, atomic output
//! folders and the composed pipelines. `main.rs` only parses arguments and reports errors.
//!
//! - [`output`]: results are written into a temporary folder beside the target and renamed
//!   at the end, so a failed run never leaves a half-written folder that looks complete.
//! - [`export`]: which axis is up in each exported file.
//! - [`manifest`]: `run.json`, read back by the later stages.
//! - [`limits`]: size caps, value ranges and the memory estimate every command checks first.
//! - [`pipeline`]: the runs the subcommands perform ([`pipeline::ReconstructConfig`] resolved
//!   once into the library parameters).
//! - [`edit`]: the edit operations and their runner (the binary turns `fluidrec edit …` into
//!   them).
//! - [`cleanup`]: what a signal removes, and the one-message panic hook.
//! - [`serve`]: the interactive editor's local web server (`fluidrec edit serve`).
//! - [`stitch`]: the chunks of a long video joined into one result folder.
//! - [`parse`]: the command line's value syntaxes (number lists, frame ranges, sizes).

pub mod cleanup;
pub mod edit;
pub mod export;
pub mod limits;
pub mod manifest;
pub mod mesh;
pub mod obstacles;
pub mod output;
pub mod parse;
pub mod pipeline;
pub mod preview;
pub mod serve;
pub mod stitch;
