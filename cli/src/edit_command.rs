//! The `fluidrec edit` command line: its clap types and how they become edit operations
//! ([`fluidrec::edit`] runs them).

use anyhow::{Context, Result};
use editing::{
    Counting, ExtractParams, FrameRange, FuseParams, Placement, Region, SelectParams, Timing,
    WeightParams,
};
use fluidrec::edit::{EditOp, ExtractOp, FuseOp, Pick, SelectOp, parse_batch, run_ops};
use std::path::PathBuf;
use std::str::FromStr;

/// The `fluidrec edit` subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum EditCommand {
    /// Select surface targets of one frame from the top view and save the selection (its ids
    /// hold for every frame of the scene).
    Select {
        /// The scene: a result folder with run.json and targets/NNNN.ply.
        #[arg(long, value_name = "DIR")]
        scene: PathBuf,
        /// The region to select.
        #[command(flatten)]
        region: RegionArgs,
        /// Output folder (selection.json, selected.ply).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Replace an existing output folder.
        #[arg(long)]
        force: bool,
    },
    /// Extract a selected feature S as its own target sequence (frames/NNNN.ply with heights
    /// relative to the local mean, feature.json).
    Extract {
        /// The scene to extract from.
        #[arg(long, value_name = "DIR")]
        scene: PathBuf,
        /// The feature S.
        #[command(flatten)]
        region: RegionArgs,
        /// Scene frames to extract, `A..B` (half-open) or `A..`; default all.
        #[arg(long, value_name = "A..B", value_parser = parse_range)]
        frames: Option<FrameRange>,
        /// Width in particles of the ring around S whose mean height is the local mean.
        #[arg(long, default_value_t = 2)]
        ring_width: usize,
        /// Output folder.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Replace an existing output folder.
        #[arg(long)]
        force: bool,
    },
    /// Fuse a feature into the area M of a scene with the dynamic weight (eqs. 12–15) and
    /// write the edited scene (run.json, targets/NNNN.ply with all layers).
    Fuse {
        /// The scene to edit.
        #[arg(long, value_name = "DIR")]
        scene: PathBuf,
        /// The feature folder written by `fluidrec edit extract`.
        #[arg(long, value_name = "DIR")]
        feature: PathBuf,
        /// The edited area M.
        #[command(flatten)]
        area: RegionArgs,
        /// Where the feature's anchor (the centroid of S) goes, `X,Y` in metres; default the
        /// centroid of M.
        #[arg(long, value_name = "X,Y", value_parser = parse_pair, allow_hyphen_values = true)]
        at: Option<[f32; 2]>,
        /// Rotation of the feature, degrees counter-clockwise seen from the top.
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        rotate: f32,
        /// Horizontal scale of the feature.
        #[arg(long, default_value_t = 1.0)]
        scale: f32,
        /// Scale of the feature's heights (relative to its local mean).
        #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
        height_scale: f32,
        /// Scene frames to edit, `A..B` or `A..`; default all (the others are copied).
        #[arg(long, value_name = "A..B", value_parser = parse_range)]
        scene_frames: Option<FrameRange>,
        /// Feature frames to use, `A..B` or `A..`; default all.
        #[arg(long, value_name = "A..B", value_parser = parse_range)]
        feature_frames: Option<FrameRange>,
        /// Hold the feature's last frame when the scene has more frames (default: loop).
        #[arg(long)]
        clamp: bool,
        /// The threshold ϖ of eq. 15 in particles; default `--varpi-fraction` × the mean of
        /// all counts C1..C4.
        #[arg(long)]
        varpi: Option<f32>,
        /// ϖ as a fraction of the mean count.
        #[arg(long, default_value_t = 0.5)]
        varpi_fraction: f32,
        /// The proportion coefficient τ of eq. 15; default 1/ϖ (ζ reaches 1 at D = ϖ).
        #[arg(long)]
        tau: Option<f32>,
        /// Count C1..C4 over the four quadrants (the paper's words taken literally) instead of
        /// along the four axes to the edge of M.
        #[arg(long)]
        quadrants: bool,
        /// Width in particles of the ring around the fused area whose mean height the
        /// feature's relative heights are added to.
        #[arg(long, default_value_t = 2)]
        ring_width: usize,
        /// Accept a feature of another particle spacing and resample it bilinearly.
        #[arg(long)]
        resample: bool,
        /// Output folder: the edited scene.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Replace an existing output folder.
        #[arg(long)]
        force: bool,
    },
    /// Open the interactive editor: a local web page to select features, place them onto an
    /// area of a second scene with a live preview of the fused heights, and save, apply and
    /// write the session as a batch file (see `fluidrec::serve`).
    Serve {
        /// Scene folders (run.json and targets/NNNN.ply); the page edits between them.
        #[arg(value_name = "SCENE_DIR", required = true)]
        scenes: Vec<PathBuf>,
        /// Port on 127.0.0.1 (0: any free port).
        #[arg(long, default_value_t = fluidrec::serve::DEFAULT_PORT)]
        port: u16,
        /// Loopback address to bind (127.0.0.1 or ::1).
        #[arg(long, default_value = "127.0.0.1")]
        host: std::net::IpAddr,
        /// Where saved features, fused scenes and batch files go (new folders only).
        #[arg(long, value_name = "DIR", default_value = "out/edits")]
        out: PathBuf,
    },
    /// Run a TOML file of edit operations in order (see examples/edits/).
    Batch {
        /// The batch file.
        file: PathBuf,
        /// Replace existing output folders.
        #[arg(long)]
        force: bool,
    },
}

/// A region on the command line; several given are intersected.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct RegionArgs {
    /// A click at X,Y (metres) selecting what the top-view id buffer shows within radius R.
    #[arg(long, value_name = "X,Y,R", value_parser = parse_click, allow_hyphen_values = true)]
    pub click: Option<[f32; 3]>,
    /// A polygon `X1,Y1;X2,Y2;X3,Y3;…` (metres): the surface targets inside it.
    #[arg(long, value_name = "X,Y;X,Y;…", allow_hyphen_values = true)]
    pub polygon: Option<Polygon>,
    /// Surface heights `MIN,MAX` (metres above the floor).
    #[arg(long, value_name = "MIN,MAX", value_parser = parse_pair, allow_hyphen_values = true)]
    pub height: Option<[f32; 2]>,
    /// A selection folder (or its selection.json) written by `fluidrec edit select`.
    #[arg(long, value_name = "DIR")]
    pub selection: Option<PathBuf>,
    /// The frame the regions are read on.
    #[arg(long, default_value_t = 0)]
    pub frame: usize,
}

/// A polygon given as `X1,Y1;X2,Y2;…`.
#[derive(Debug, Clone, PartialEq)]
pub struct Polygon(pub Vec<[f32; 2]>);

impl FromStr for Polygon {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        s.split(';')
            .filter(|v| !v.trim().is_empty())
            .map(parse_pair)
            .collect::<Result<Vec<_>, _>>()
            .map(Polygon)
    }
}

fn parse_click(s: &str) -> Result<[f32; 3], String> {
    fluidrec::parse::floats::<3>(s)
}

fn parse_pair(s: &str) -> Result<[f32; 2], String> {
    fluidrec::parse::floats::<2>(s)
}

fn parse_range(s: &str) -> Result<FrameRange, String> {
    let (start, end) = fluidrec::parse::frame_range(s)?;
    Ok(FrameRange {
        start,
        end: end.unwrap_or(usize::MAX),
    })
}

impl RegionArgs {
    fn to_pick(&self) -> Pick {
        let mut regions = Vec::new();
        if let Some([x, y, radius]) = self.click {
            regions.push(Region::Click { x, y, radius });
        }
        if let Some(p) = &self.polygon {
            regions.push(Region::Polygon {
                points: p.0.clone(),
            });
        }
        if let Some([min, max]) = self.height {
            regions.push(Region::Height { min, max });
        }
        Pick {
            selection: self
                .selection
                .as_ref()
                .map(|p| p.to_string_lossy().into_owned()),
            regions,
            frame: self.frame,
            render: SelectParams::default(),
        }
    }
}

/// Run one `fluidrec edit` subcommand; prints a summary unless `quiet`.
pub fn run_edit(cmd: &EditCommand, quiet: bool) -> Result<()> {
    let (op, force) = match cmd {
        EditCommand::Batch { file, force } => {
            let text = fluidrec::limits::read_text_capped(file, fluidrec::limits::MAX_TEXT_FILE)?;
            let batch =
                parse_batch(&text).with_context(|| format!("{} is not valid", file.display()))?;
            run_ops(&batch.ops, *force, quiet)?;
            return Ok(());
        }
        EditCommand::Serve {
            scenes,
            port,
            host,
            out,
        } => {
            return fluidrec::serve::run(fluidrec::serve::ServeConfig {
                scenes: scenes.clone(),
                out: out.clone(),
                host: *host,
                port: *port,
                ..fluidrec::serve::ServeConfig::new(vec![], PathBuf::new())
            });
        }
        EditCommand::Select {
            scene,
            region,
            out,
            force,
        } => (
            {
                let pick = region.to_pick();
                EditOp::Select(SelectOp {
                    scene: scene.clone(),
                    name: None,
                    out: Some(out.clone()),
                    selection: pick.selection,
                    regions: pick.regions,
                    frame: pick.frame,
                    render: pick.render,
                })
            },
            *force,
        ),
        EditCommand::Extract {
            scene,
            region,
            frames,
            ring_width,
            out,
            force,
        } => (
            EditOp::Extract(ExtractOp {
                scene: scene.clone(),
                name: None,
                out: out.clone(),
                select: region.to_pick(),
                frames: *frames,
                params: ExtractParams {
                    ring_width: *ring_width,
                },
            }),
            *force,
        ),
        EditCommand::Fuse {
            scene,
            feature,
            area,
            at,
            rotate,
            scale,
            height_scale,
            scene_frames,
            feature_frames,
            clamp,
            varpi,
            varpi_fraction,
            tau,
            quadrants,
            ring_width,
            resample,
            out,
            force,
        } => (
            EditOp::Fuse(FuseOp {
                scene: scene.clone(),
                feature: feature.to_string_lossy().into_owned(),
                out: out.clone(),
                area: area.to_pick(),
                params: FuseParams {
                    placement: Placement {
                        position: *at,
                        rotation_deg: *rotate,
                        scale: *scale,
                        height_scale: *height_scale,
                    },
                    scene_frames: *scene_frames,
                    feature_frames: *feature_frames,
                    timing: if *clamp { Timing::Clamp } else { Timing::Loop },
                    weight: WeightParams {
                        counting: if *quadrants {
                            Counting::Quadrants
                        } else {
                            Counting::Axes
                        },
                        varpi: *varpi,
                        varpi_fraction: *varpi_fraction,
                        tau: *tau,
                    },
                    ring_width: *ring_width,
                    resample: *resample,
                },
            }),
            *force,
        ),
    };
    run_ops(std::slice::from_ref(&op), force, quiet)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clap_interface_is_consistent() {
        use clap::CommandFactory;
        crate::Cli::command().debug_assert();
    }

    #[test]
    fn arguments_parse() {
        assert_eq!(parse_click("1, 2.5,0.3").unwrap(), [1.0, 2.5, 0.3]);
        assert!(parse_click("1,2").is_err());
        assert!(parse_pair("a,b").is_err());
        assert_eq!(
            parse_range("2..7").unwrap(),
            FrameRange { start: 2, end: 7 }
        );
        assert_eq!(parse_range("3..").unwrap().end, usize::MAX);
        assert!(parse_range("3").is_err());
        let p: Polygon = "0,0; 1,0; 1,1".parse().unwrap();
        assert_eq!(p.0.len(), 3);
    }
}
