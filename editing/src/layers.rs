//! From a fusion to an edited scene: the refusal of a fusion that changes nothing and the
//! rebuild of the target layers below the fused surface layers.

use crate::{EditError, Fusion, TargetParticles};
use guiding::GuidingModel;
use sph_core::Real;

/// How a scene's target particles are layered below their surface layer (λ = 0): what a
/// fused surface layer is rebuilt into before it guides a fluid ([`Fusion::frame_targets`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TargetLayout {
    /// The surface layer alone: the single-layer model of Nie et al. 2019
    /// ([`GuidingModel::Nie2019`]).
    SurfaceOnly,
    /// The adaptive multilayer model ([`GuidingModel::Multilayer`]): copies of the surface
    /// layer every `layer_step` down to the floor, as [`guiding::target_layers`] makes them
    /// for a guided run.
    Multilayer {
        /// The scene's particle spacing (the copies stop half of it above the floor).
        spacing: Real,
        /// The step between layers (the support radius `h` by default, see
        /// [`guiding::LayerStep`]).
        layer_step: Real,
    },
}

impl TargetLayout {
    /// The layout of targets made for `model` at `spacing`, with layers `layer_step` apart
    /// (unused by the single-layer model).
    pub fn for_model(model: &GuidingModel, spacing: Real, layer_step: Real) -> Self {
        match model {
            GuidingModel::Nie2019 { .. } => TargetLayout::SurfaceOnly,
            _ => TargetLayout::Multilayer {
                spacing,
                layer_step,
            },
        }
    }

    /// The layout of a scene whose model is recorded by name ([`GuidingModel::name`], as a
    /// result's manifest holds it): the surface layer alone for `nie2019`, the multilayer
    /// copies for any other name.
    pub fn for_model_name(name: &str, spacing: Real, layer_step: Real) -> Self {
        let single = GuidingModel::Nie2019 { delta_h: 0.0 };
        if name == single.name() {
            TargetLayout::SurfaceOnly
        } else {
            TargetLayout::Multilayer {
                spacing,
                layer_step,
            }
        }
    }

    /// The full target particles of one surface layer in this layout: the layer itself, or
    /// [`guiding::target_layers`] of it.
    pub fn targets(&self, surface: &TargetParticles) -> TargetParticles {
        match *self {
            TargetLayout::SurfaceOnly => surface.clone(),
            TargetLayout::Multilayer {
                spacing,
                layer_step,
            } => guiding::target_layers(surface, spacing, layer_step),
        }
    }
}

impl Fusion {
    /// Refuse a fusion whose every weight ζ is 0 (a fused area that is all edge, eq. 15):
    /// it would hand back the scene unchanged and call it edited.
    ///
    /// # Errors
    /// [`EditError::NothingWeighted`] with the number of particles fused.
    pub fn check_weighted(&self) -> Result<(), EditError> {
        let weighted: usize = self.report.iter().map(|r| r.weighted).sum();
        if weighted > 0 {
            Ok(())
        } else {
            Err(EditError::NothingWeighted {
                fused: self.report.iter().map(|r| r.fused).sum(),
            })
        }
    }

    /// The full target particles of scene frame `frame` after the fusion, when the fusion
    /// edited it: its fused surface layer rebuilt in `layout` (the lower layers recomputed
    /// from the new heights). `None` for a frame the fusion did not edit (the scene's own
    /// targets stand) or that the scene does not have.
    pub fn frame_targets(&self, frame: usize, layout: &TargetLayout) -> Option<TargetParticles> {
        let edited = self.report.iter().any(|r| r.scene_frame == frame);
        let surface = self.frames.get(frame).filter(|_| edited)?;
        Some(layout.targets(surface))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ExtractParams, FuseParams, Region, SelectParams, extract, fuse, select};
    use guiding::{Grid2, surface_targets};
    use proptest::prelude::*;

    const D: Real = 0.01;

    fn scene(frames: usize) -> Vec<TargetParticles> {
        (0..frames)
            .map(|t| {
                let bump = move |x: Real, y: Real| {
                    0.1 + 0.02
                        * (-((x - 0.1 - 0.01 * t as Real).powi(2) + (y - 0.1).powi(2)) / 0.001)
                            .exp()
                };
                let height = Grid2::from_fn(40, 40, D, bump);
                let zero = Grid2::constant(40, 40, D, 0.0);
                surface_targets(&height, &zero, &zero, &zero, D, 0.1).unwrap()
            })
            .collect()
    }

    fn fused(frames: &[TargetParticles], radius: Real, params: &FuseParams) -> Fusion {
        let click = Region::Click {
            x: 0.1,
            y: 0.1,
            radius: 0.07,
        };
        let s = select(&frames[0], D, &click, &SelectParams::default()).unwrap();
        let feature = extract(frames, D, &s, &ExtractParams::default()).unwrap();
        let area = Region::Click {
            x: 0.3,
            y: 0.3,
            radius,
        };
        let m = select(&frames[0], D, &area, &SelectParams::default()).unwrap();
        let mut params = *params;
        params.placement.position = Some([0.3, 0.3]);
        fuse(frames, D, &m, &feature, &params).unwrap()
    }

    #[test]
    fn the_layout_follows_the_model() {
        let multi = TargetLayout::Multilayer {
            spacing: D,
            layer_step: 0.02,
        };
        assert_eq!(
            TargetLayout::for_model(&GuidingModel::Multilayer, D, 0.02),
            multi
        );
        assert_eq!(
            TargetLayout::for_model(&GuidingModel::Nie2019 { delta_h: -0.015 }, D, 0.02),
            TargetLayout::SurfaceOnly
        );
        assert_eq!(
            TargetLayout::for_model_name("nie2019", D, 0.02),
            TargetLayout::SurfaceOnly
        );
        assert_eq!(TargetLayout::for_model_name("multilayer", D, 0.02), multi);
        assert_eq!(TargetLayout::for_model_name("", D, 0.02), multi);
    }

    #[test]
    fn edited_frames_get_their_layers_rebuilt_the_others_none() {
        let frames = scene(4);
        let params = FuseParams {
            scene_frames: Some(crate::FrameRange { start: 1, end: 3 }),
            ..FuseParams::default()
        };
        let fusion = fused(&frames, 0.09, &params);
        fusion.check_weighted().unwrap();
        let layout = TargetLayout::Multilayer {
            spacing: D,
            layer_step: 0.02,
        };
        for k in [0, 3, 4, 100] {
            assert_eq!(fusion.frame_targets(k, &layout), None, "frame {k}");
        }
        for k in [1, 2] {
            let full = fusion.frame_targets(k, &layout).unwrap();
            assert_eq!(full, guiding::target_layers(&fusion.frames[k], D, 0.02));
            assert_eq!(full.surface_layer(), fusion.frames[k]);
            assert!(full.len() > 3 * fusion.frames[k].len());
            assert_eq!(
                fusion.frame_targets(k, &TargetLayout::SurfaceOnly),
                Some(fusion.frames[k].clone())
            );
        }
    }

    #[test]
    fn a_fusion_that_is_all_edge_is_refused() {
        let frames = scene(2);
        // A click that selects a single site: it is all edge, so every ζ is 0.
        let fusion = fused(&frames, 0.004, &FuseParams::default());
        assert!(fusion.report.iter().all(|r| r.weighted == 0));
        let err = fusion.check_weighted().unwrap_err();
        let fused: usize = fusion.report.iter().map(|r| r.fused).sum();
        assert_eq!(err, EditError::NothingWeighted { fused });
        assert_eq!(
            err.to_string(),
            format!(
                "the fusion would change nothing: all {fused} particles of the fused area lie \
                 on its edge, where the weight ζ is 0 (eq. 15); pick a larger area or feature"
            )
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        #[test]
        fn rebuilt_layers_keep_the_fused_surface_and_its_columns(
            radius in 0.004f32..0.15,
            layer_step in 0.005f32..0.05,
        ) {
            let frames = scene(1);
            let fusion = fused(&frames, radius, &FuseParams::default());
            let weighted = fusion.report[0].weighted > 0;
            prop_assert_eq!(fusion.check_weighted().is_ok(), weighted);
            let layout = TargetLayout::Multilayer { spacing: D, layer_step };
            let full = fusion.frame_targets(0, &layout).unwrap();
            prop_assert_eq!(full.surface_layer(), fusion.frames[0].clone());
            let site = |id: u32| id as usize % fusion.frames[0].len();
            for k in 0..full.len() {
                // Every copy lies below its surface target, on its column, with its velocity.
                let top = site(full.ids[k]);
                let (p, q) = (full.positions[k], fusion.frames[0].positions[top]);
                prop_assert_eq!((p.x, p.y), (q.x, q.y));
                prop_assert!(p.z <= q.z && p.z >= 0.5 * D - 1e-6);
                prop_assert_eq!(full.velocities[k], fusion.frames[0].velocities[top]);
            }
        }
    }
}
