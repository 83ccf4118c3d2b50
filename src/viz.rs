//! A thin layer over rerun: every run saves `recording.rrd` in its folder, and can also stream
//! live to a viewer (`--spawn` starts one, `--connect URL` joins a running one).
//!
//! # One vocabulary for every experiment
//! The same names serve as rerun entity paths and as `metrics.csv` columns:
//!
//! | prefix | what | examples |
//! |---|---|---|
//! | `losses/` | what an optimiser minimises | `losses/critic`, `losses/actor`, `losses/train_mse` |
//! | `charts/` | statistics of training or of the run | `charts/episodic_return`, `charts/alpha`, `charts/disagreement`, `charts/planner_iteration_s` |
//! | `eval/` | measured against ground truth or with the test-time policy | `eval/return`, `eval/solved`, `eval/rmse/<method>/mean`, `eval/mse`, `eval/site_error_mean` |
//! | `cost/` | the MPC task's cost, each term of eq. 5.3 | `cost/total`, `cost/site_<marker>`, `cost/ctrl`, `cost/planner` |
//! | `world/` | the 3-D scene | `world/humanoid`, `world/cartpole/pole` |
//! | `maps/` | images over a state grid | `maps/seed_<k>/q/member<l>` |
//!
//! Per-seed series end in `/seed_<k>` (`eval/return/seed_0`); a run folder with several seeds
//! keeps one `metrics.csv` per seed (`seed<k>/`) or one column per seed. Every scalar is logged
//! on one sequence timeline, `global_step`: environment steps for RL, training steps for
//! policy evaluation and model fits, control steps for MPC and scripted rollouts.
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use plotters::style::colors::colormaps::{ColorMap, ViridisRGB};
use rerun::blueprint::{
    Blueprint, BlueprintActivation, BlueprintPanel, ContainerLike, SelectionPanel, TimePanel,
};
use rerun::sink::{FileSink, GrpcSink, LogSink};

/// Where to stream besides the file.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum Live {
    /// File only.
    #[default]
    Off,
    /// Start a viewer and stream to it.
    Spawn,
    /// Stream to a running viewer at this URL (e.g. `rerun+http://127.0.0.1:9876/proxy`).
    Connect(String),
}

/// The rerun viewer executable: the project's own (`.deps/venv/bin/rerun`, installed by
/// `scripts/setup.sh`), `$EMBODIED_RERUN`, or `rerun` on `PATH`.
pub fn viewer_executable() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("EMBODIED_RERUN") {
        return Some(PathBuf::from(p));
    }
    let local = Path::new(env!("CARGO_MANIFEST_DIR")).join(".deps/venv/bin/rerun");
    if local.is_file() {
        return Some(local);
    }
    std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|d| d.join("rerun"))
            .find(|p| p.is_file())
    })
}

/// An 8-bit RGBA colour, unmultiplied.
pub type Rgba = [u8; 4];
/// A point in the 3-D scene.
pub type Point = [f32; 3];

/// An open recording.
pub struct Viz {
    rec: rerun::RecordingStream,
    rrd: PathBuf,
}

impl Viz {
    /// Opens `rrd` for writing (and a live sink per `live`). `app_id` ties the recording to its
    /// blueprint: the viewer applies a blueprint to recordings of the same application id.
    pub fn create(app_id: &'static str, run_name: &str, rrd: &Path, live: &Live) -> Result<Self> {
        let file = FileSink::new(rrd)
            .with_context(|| format!("cannot create recording {}", rrd.display()))?;
        let mut sinks: Vec<Box<dyn LogSink>> = vec![Box::new(file)];
        let url = match live {
            Live::Off => None,
            Live::Spawn => {
                let exe = viewer_executable()
                    .context("--spawn: no rerun viewer found (run scripts/setup.sh, or pip install rerun-sdk==0.36.3)")?;
                let opts = rerun::SpawnOptions {
                    executable_path: Some(exe.to_string_lossy().into_owned()),
                    ..Default::default()
                };
                let info = rerun::spawn(&opts)
                    .map_err(|e| anyhow::anyhow!("--spawn: cannot start the viewer: {e}"))?;
                Some(format!("rerun+http://127.0.0.1:{}/proxy", info.port))
            }
            Live::Connect(u) => Some(u.clone()),
        };
        if let Some(u) = url {
            let uri = u
                .parse()
                .map_err(|e| anyhow::anyhow!("--connect {u}: not a rerun URL ({e}); expected e.g. rerun+http://127.0.0.1:9876/proxy"))?;
            sinks.push(Box::new(GrpcSink::new(uri)));
        }
        let rec = rerun::RecordingStreamBuilder::new(app_id)
            .recording_name(run_name)
            .set_sinks(sinks)
            .with_context(|| format!("cannot open the recording stream for {}", rrd.display()))?;
        Ok(Self {
            rec,
            rrd: rrd.to_path_buf(),
        })
    }

    /// The underlying stream, for archetypes this module has no helper for.
    pub fn rec(&self) -> &rerun::RecordingStream {
        &self.rec
    }

    /// Embeds `bp` as the recording's default layout.
    pub fn blueprint(&self, bp: &Blueprint) -> Result<()> {
        bp.send(
            &self.rec,
            BlueprintActivation {
                make_active: true,
                make_default: true,
            },
        )?;
        Ok(())
    }

    /// Sets the current position on a sequence timeline (e.g. `global_step`).
    pub fn set_step(&self, timeline: &'static str, step: i64) {
        self.rec.set_time_sequence(timeline, step);
    }

    /// Logs one scalar at the current time.
    pub fn scalar(&self, path: &str, value: f64) -> Result<()> {
        Ok(self.rec.log(path, &rerun::Scalars::single(value))?)
    }

    /// Logs named scalars under `prefix/`.
    pub fn scalars(&self, prefix: &str, values: &[(&str, f64)]) -> Result<()> {
        for (k, v) in values {
            self.scalar(&format!("{prefix}/{k}"), *v)?;
        }
        Ok(())
    }

    /// Boxes with centres, half sizes and orientations (quaternions `[x, y, z, w]`), in one
    /// colour for all or one per box.
    pub fn boxes(
        &self,
        path: &str,
        centers: &[Point],
        half_sizes: &[Point],
        quats_xyzw: &[[f32; 4]],
        rgba: &[Rgba],
    ) -> Result<()> {
        let b = rerun::Boxes3D::from_centers_and_half_sizes(
            centers.iter().copied(),
            half_sizes.iter().copied(),
        )
        .with_quaternions(quats_xyzw.iter().map(|q| rerun::Quaternion::from_xyzw(*q)))
        .with_colors(rgba.iter().map(|c| color(*c)))
        .with_fill_mode(rerun::FillMode::Solid);
        Ok(self.rec.log(path, &b)?)
    }

    /// Capsules from segment endpoints and radii, in one colour for all or one per capsule.
    pub fn capsules(
        &self,
        path: &str,
        from: &[Point],
        to: &[Point],
        radii: &[f32],
        rgba: &[Rgba],
    ) -> Result<()> {
        let c = rerun::Capsules3D::from_endpoints_and_radii(
            from.iter().copied(),
            to.iter().copied(),
            radii.iter().copied(),
        )
        .with_colors(rgba.iter().map(|c| color(*c)));
        Ok(self.rec.log(path, &c)?)
    }

    /// Spheres (drawn as points with radii).
    pub fn spheres(&self, path: &str, centers: &[Point], radius: f32, rgba: Rgba) -> Result<()> {
        let p = rerun::Points3D::new(centers.iter().copied())
            .with_radii([radius])
            .with_colors([color(rgba)]);
        Ok(self.rec.log(path, &p)?)
    }

    /// Straight segments `a → b`, one per pair, in one colour for all or one per segment,
    /// with radii per segment when given (else the viewer's default width).
    pub fn segments(
        &self,
        path: &str,
        pairs: &[(Point, Point)],
        rgba: &[Rgba],
        radii: Option<&[f32]>,
    ) -> Result<()> {
        let mut l = rerun::LineStrips3D::new(pairs.iter().map(|&(a, b)| vec![a, b]))
            .with_colors(rgba.iter().map(|c| color(*c)));
        if let Some(r) = radii {
            l = l.with_radii(r.iter().copied());
        }
        Ok(self.rec.log(path, &l)?)
    }

    /// A pinhole camera at `target + offset` looking at `target` (z up), for a 2D view that
    /// follows what it looks at (the 3D view's own eye cannot be set from Rust's blueprint API).
    pub fn look_at_camera(&self, path: &str, target: Point, offset: Point) -> Result<()> {
        let norm = |v: [f32; 3]| {
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-9);
            [v[0] / n, v[1] / n, v[2] / n]
        };
        let cross = |a: [f32; 3], b: [f32; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let eye = [
            target[0] + offset[0],
            target[1] + offset[1],
            target[2] + offset[2],
        ];
        // the camera's axes in the world: x right, y down, z forward (rerun's RDF)
        let f = norm([-offset[0], -offset[1], -offset[2]]);
        let r = norm(cross(f, [0.0, 0.0, 1.0]));
        let d = cross(f, r);
        self.rec.log(
            path,
            &rerun::Transform3D::from_translation_mat3x3(eye, [r, d, f]),
        )?;
        self.rec.log(
            path,
            &rerun::Pinhole::from_focal_length_and_resolution([900.0, 900.0], [1280.0, 720.0]),
        )?;
        Ok(())
    }

    /// One polyline.
    pub fn line_strip(
        &self,
        path: &str,
        points: &[Point],
        rgba: Rgba,
        static_: bool,
    ) -> Result<()> {
        let l = rerun::LineStrips3D::new([points.to_vec()]).with_colors([color(rgba)]);
        if static_ {
            Ok(self.rec.log_static(path, &l)?)
        } else {
            Ok(self.rec.log(path, &l)?)
        }
    }

    /// A `height x width` grid (row-major, row 0 at the top) as a viridis-coloured image.
    pub fn heatmap(&self, path: &str, values: &[f32], width: usize, height: usize) -> Result<()> {
        let rgb = heatmap_rgb(values, width, height);
        Ok(self.rec.log(
            path,
            &rerun::Image::from_rgb24(rgb, [width as u32, height as u32]),
        )?)
    }

    /// Flushes everything to disk (and the live viewer) and returns the `.rrd` path.
    pub fn finish(self) -> Result<PathBuf> {
        self.rec
            .flush_blocking()
            .map_err(|e| anyhow::anyhow!("cannot flush {}: {e}", self.rrd.display()))?;
        Ok(self.rrd)
    }
}

/// An 8-bit RGBA colour.
fn color(rgba: [u8; 4]) -> rerun::Color {
    rerun::Color::from_unmultiplied_rgba(rgba[0], rgba[1], rgba[2], rgba[3])
}

/// Viridis RGB bytes of a grid, scaled to its own min..max (non-finite cells black).
pub fn heatmap_rgb(values: &[f32], width: usize, height: usize) -> Vec<u8> {
    assert_eq!(
        values.len(),
        width * height,
        "heatmap: values must be width*height"
    );
    let finite = values.iter().copied().filter(|v| v.is_finite());
    let (lo, hi) = finite.fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let span = if hi > lo { hi - lo } else { 1.0 };
    let mut out = Vec::with_capacity(values.len() * 3);
    for v in values {
        if v.is_finite() {
            let c = ViridisRGB.get_color_normalized((v - lo) / span, 0.0, 1.0);
            out.extend_from_slice(&[c.0, c.1, c.2]);
        } else {
            out.extend_from_slice(&[0, 0, 0]);
        }
    }
    out
}

/// Every experiment's layout opens the same way: the time cursor follows the newest data on
/// `timeline` (a finished run opens at its end, where the final results are; a live one keeps
/// up), and the blueprint and selection panels start folded so that the views get a laptop
/// screen's width (issue 32).
pub fn layout(root: impl Into<ContainerLike>, timeline: &str) -> Blueprint {
    use rerun::blueprint::components::{PanelState, PlayState};
    Blueprint::new(root)
        .with_time_panel(
            TimePanel::new()
                .with_timeline(timeline)
                .with_play_state(PlayState::Following)
                .with_state(PanelState::Collapsed),
        )
        .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
}

/// Writes `bp` as a standalone blueprint file (`.rbl`) for `app_id`, loadable on any
/// recording of that application in the viewer.
pub fn write_blueprint_file(app_id: &'static str, bp: &Blueprint, path: &Path) -> Result<()> {
    let rec = rerun::RecordingStreamBuilder::new(app_id)
        .save(path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    bp.send(
        &rec,
        BlueprintActivation {
            make_active: true,
            make_default: true,
        },
    )?;
    rec.flush_blocking()
        .map_err(|e| anyhow::anyhow!("cannot flush {}: {e}", path.display()))?;
    Ok(())
}

/// Draws every capsule, sphere, box and cylinder geom of `sim` (current positions) under
/// `path`, in one archetype per shape kind, in `rgba` or, with `None`, in each geom's own
/// colour from the model (transparency included). Planes are skipped (the ground is drawn
/// once).
pub fn log_geoms(viz: &Viz, sim: &envs::Sim, path: &str, rgba: Option<[u8; 4]>) -> Result<()> {
    use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
    let m = sim.model().ffi();
    let d = sim.data();
    let (xpos, xmat) = (d.geom_xpos(), d.geom_xmat());
    let (mut cf, mut ct, mut cr, mut cc) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut sc, mut sr, mut scc) = (Vec::new(), Vec::new(), Vec::new());
    let (mut bc, mut bh, mut bq, mut bcc) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for g in 0..m.ngeom as usize {
        // SAFETY: per-geom arrays have ngeom entries (size: 3·ngeom, rgba: 4·ngeom).
        let (ty, size, own) = unsafe {
            let at = |i: usize| *m.geom_size.add(3 * g + i);
            let c = |i: usize| (*m.geom_rgba.add(4 * g + i)).clamp(0.0, 1.0);
            (
                *m.geom_type.add(g) as u32,
                [at(0), at(1), at(2)],
                [0, 1, 2, 3].map(|i| (c(i) * 255.0).round() as u8),
            )
        };
        let col = rgba.unwrap_or(own);
        let p = xpos[g];
        let r = xmat[g];
        let z = [r[2], r[5], r[8]];
        let f = |v: [f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
        match ty {
            // mjGEOM_SPHERE
            2 => {
                sc.push(f(p));
                sr.push(size[0] as f32);
                scc.push(col);
            }
            // mjGEOM_CAPSULE, mjGEOM_CYLINDER (drawn as capsules)
            3 | 5 => {
                let h = size[1];
                cf.push(f([p[0] - z[0] * h, p[1] - z[1] * h, p[2] - z[2] * h]));
                ct.push(f([p[0] + z[0] * h, p[1] + z[1] * h, p[2] + z[2] * h]));
                cr.push(size[0] as f32);
                cc.push(col);
            }
            // mjGEOM_BOX
            6 => {
                let rot = Rotation3::from_matrix_unchecked(Matrix3::from_row_slice(&r));
                let q = UnitQuaternion::from_rotation_matrix(&rot);
                bc.push(f(p));
                bh.push(f(size));
                bq.push([q.i as f32, q.j as f32, q.k as f32, q.w as f32]);
                bcc.push(col);
            }
            _ => {}
        }
    }
    if !cf.is_empty() {
        viz.capsules(&format!("{path}/capsules"), &cf, &ct, &cr, &cc)?;
        // their axes as lines too: 2D views through a pinhole project lines, not capsules
        let axes: Vec<(Point, Point)> = cf.iter().copied().zip(ct.iter().copied()).collect();
        let half: Vec<f32> = cr.iter().map(|r| 0.5 * r).collect();
        viz.segments(&format!("{path}/bones"), &axes, &cc, Some(&half))?;
    }
    if !sc.is_empty() {
        let pts = rerun::Points3D::new(sc)
            .with_radii(sr)
            .with_colors(scc.into_iter().map(color));
        viz.rec().log(format!("{path}/spheres"), &pts)?;
    }
    if !bc.is_empty() {
        viz.boxes(&format!("{path}/boxes"), &bc, &bh, &bq, &bcc)?;
    }
    Ok(())
}

/// What a saved recording holds, read back from its `.rrd`: the entity paths logged to the
/// recording store, and the views its blueprint declares. Tests use it to check that every
/// view of a layout shows something the experiment logs.
#[derive(Debug, Default)]
pub struct RecordingContents {
    /// Every entity path with data in the recording (not the blueprint), e.g. `/losses/nll`.
    pub entities: std::collections::BTreeSet<String>,
    /// Every view of the recording's blueprint.
    pub views: Vec<ViewContents>,
}

/// One blueprint view as the viewer reads it.
#[derive(Debug, Default, Clone)]
pub struct ViewContents {
    /// Its title.
    pub name: String,
    /// Its space origin, e.g. `/charts`.
    pub origin: String,
    /// Its entity queries (`+ $origin/**`, `- $origin/planner`; no sign includes).
    pub queries: Vec<String>,
}

impl ViewContents {
    /// Whether the view shows `entity`: some inclusion matches it and no exclusion does
    /// (`path/**` is the path and everything below it).
    pub fn shows(&self, entity: &str) -> bool {
        let origin = self.origin.trim_end_matches('/');
        let matches = |expr: &str| {
            let expr = expr.trim().replace("$origin", origin);
            let expr = format!("/{}", expr.trim_start_matches('/'));
            match expr.strip_suffix("/**") {
                Some(base) => {
                    base.is_empty() || entity == base || entity.starts_with(&format!("{base}/"))
                }
                None => entity == expr,
            }
        };
        let (mut inc, mut exc) = (false, false);
        for q in &self.queries {
            let q = q.trim();
            match q.strip_prefix('-') {
                Some(e) => exc |= matches(e),
                None => inc |= matches(q.strip_prefix('+').unwrap_or(q)),
            }
        }
        inc && !exc
    }
}

impl RecordingContents {
    /// Decodes `rrd`.
    pub fn read(rrd: &Path) -> Result<Self> {
        use rerun::external::re_log_encoding::DecoderApp;
        use rerun::external::re_log_types::{LogMsg, StoreKind};
        use rerun::log::Chunk;
        let file =
            std::fs::File::open(rrd).with_context(|| format!("cannot open {}", rrd.display()))?;
        let mut out = Self::default();
        let mut views = std::collections::BTreeMap::<String, ViewContents>::new();
        for msg in DecoderApp::decode_lazy(std::io::BufReader::new(file)) {
            let msg =
                msg.with_context(|| format!("{}: not a readable recording", rrd.display()))?;
            let LogMsg::ArrowMsg(store, arrow) = msg else {
                continue;
            };
            let chunk = Chunk::from_arrow_msg(&arrow)?;
            let path = chunk.entity_path().to_string();
            if store.kind() == StoreKind::Recording {
                out.entities.insert(path);
                continue;
            }
            // a view is the entity `/view/<uuid>` (ViewBlueprint: name, origin) and its child
            // `ViewContents` (the queries)
            let Some(rest) = path.strip_prefix("/view/") else {
                continue;
            };
            let (id, child) = rest.split_once('/').unwrap_or((rest, ""));
            let view = views.entry(id.to_string()).or_default();
            let strings = |suffix: &str| -> Vec<String> {
                chunk
                    .components_identifiers()
                    .filter(|c| c.as_str().ends_with(suffix))
                    .flat_map(|c| {
                        chunk
                            .iter_slices::<String>(c)
                            .flatten()
                            .map(|v| v.to_string())
                    })
                    .collect()
            };
            match child {
                "" => {
                    if let Some(n) = strings("display_name").pop() {
                        view.name = n;
                    }
                    if let Some(o) = strings("space_origin").pop() {
                        view.origin = format!("/{}", o.trim_start_matches('/'));
                    }
                }
                "ViewContents" => view.queries.extend(strings("query")),
                _ => {}
            }
        }
        out.views = views.into_values().collect();
        Ok(out)
    }

    /// The views that show no logged entity.
    pub fn empty_views(&self) -> Vec<&ViewContents> {
        self.views
            .iter()
            .filter(|v| !self.entities.iter().any(|e| v.shows(e)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rerun::blueprint::{Horizontal, TimeSeriesView};

    /// A recording read back names what was logged and the views of its layout, and a view
    /// whose origin holds nothing (a typo, a renamed path) is found empty.
    #[test]
    fn recording_contents_find_a_view_without_data() {
        let dir = tempfile::tempdir().unwrap();
        let rrd = dir.path().join("r.rrd");
        let viz = Viz::create("embodied_test", "t", &rrd, &Live::Off).unwrap();
        let bp = layout(
            Horizontal::new([
                TimeSeriesView::new("losses").with_origin("losses").into(),
                TimeSeriesView::new("typo").with_origin("loses").into(),
                TimeSeriesView::new("one series")
                    .with_origin("eval/return")
                    .into(),
                TimeSeriesView::new("a query naming nothing logged")
                    .with_origin("losses")
                    .with_contents(["+ $origin/actor/**"])
                    .into(),
                TimeSeriesView::new("all of it excluded")
                    .with_origin("losses")
                    .with_contents(["+ $origin/**", "- $origin/critic/**"])
                    .into(),
            ]),
            "global_step",
        );
        viz.blueprint(&bp).unwrap();
        viz.set_step("global_step", 0);
        viz.scalar("losses/critic/seed_0", 1.0).unwrap();
        viz.scalar("eval/return", 2.0).unwrap();
        viz.finish().unwrap();
        let c = RecordingContents::read(&rrd).unwrap();
        assert!(
            c.entities.contains("/losses/critic/seed_0"),
            "{:?}",
            c.entities
        );
        assert_eq!(c.views.len(), 5, "{:?}", c.views);
        let mut empty: Vec<&str> = c.empty_views().iter().map(|v| v.name.as_str()).collect();
        empty.sort();
        assert_eq!(
            empty,
            [
                "a query naming nothing logged",
                "all of it excluded",
                "typo"
            ],
            "{:?}",
            c.views
        );
    }
}
