//! PNG learning curves from `metrics.csv` (plotters): one chart per scalar, mean ± std over
//! runs when several run folders (seeds) are given.
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{bail, Context, Result};
use plotters::prelude::*;

use crate::run::MetricsTable;

/// Registers a TrueType font for chart text (DejaVu Sans from the system, or the file named
/// by `$EMBODIED_FONT`); returns false when none is found, and charts are drawn without text.
fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| {
        let candidates = [
            std::env::var("EMBODIED_FONT").unwrap_or_default(),
            "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf".into(),
            "/usr/share/fonts/TTF/DejaVuSans.ttf".into(),
            "/usr/share/fonts/dejavu/DejaVuSans.ttf".into(),
        ];
        for c in candidates.iter().filter(|c| !c.is_empty()) {
            if let Ok(bytes) = std::fs::read(c) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        eprintln!("plot: no TrueType font found (set EMBODIED_FONT to a .ttf); drawing charts without text");
        false
    })
}

/// One curve: x values and, per x, mean and std (std 0 for a single run).
#[derive(Clone, Debug)]
pub struct Curve {
    /// Legend label.
    pub label: String,
    /// x (steps).
    pub x: Vec<f64>,
    /// Mean over runs.
    pub mean: Vec<f64>,
    /// Std over runs.
    pub std: Vec<f64>,
}

/// Mean and population standard deviation of `values` (NaN, NaN when empty).
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    (
        mean,
        (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt(),
    )
}

/// Mean ± std of one column over several runs, on the steps every run has (finite values only).
pub fn aggregate(tables: &[MetricsTable], column: &str, label: &str) -> Option<Curve> {
    let first = tables.first()?;
    first.column(column)?;
    let mut curve = Curve {
        label: label.into(),
        x: vec![],
        mean: vec![],
        std: vec![],
    };
    for (i, &step) in first.steps.iter().enumerate() {
        let mut vals = vec![first.column(column)?[i]];
        for t in &tables[1..] {
            let j = t.steps.iter().position(|&s| s == step);
            match (j, t.column(column)) {
                (Some(j), Some(c)) => vals.push(c[j]),
                _ => {
                    vals.clear();
                    break;
                }
            }
        }
        if vals.is_empty() || vals.iter().any(|v| !v.is_finite()) {
            continue;
        }
        let (m, sd) = mean_std(&vals);
        curve.x.push(step as f64);
        curve.mean.push(m);
        curve.std.push(sd);
    }
    (!curve.x.is_empty()).then_some(curve)
}

/// Draws curves (mean line and a ±std band each) into a PNG.
pub fn draw(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    curves: &[Curve],
    log_y: bool,
) -> Result<()> {
    if curves.is_empty() {
        bail!("plot {}: nothing to draw", path.display());
    }
    let text = font_ready();
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for c in curves {
        for i in 0..c.x.len() {
            x0 = x0.min(c.x[i]);
            x1 = x1.max(c.x[i]);
            y0 = y0.min(c.mean[i] - c.std[i]);
            y1 = y1.max(c.mean[i] + c.std[i]);
        }
    }
    if log_y {
        // the lowest positive band edge, else the lowest positive mean: one curve's band
        // reaching below 0 must not lift the floor above another curve's band
        let positive_min =
            |v: &mut dyn Iterator<Item = f64>| v.filter(|v| *v > 0.0).fold(f64::INFINITY, f64::min);
        let lo_mean = positive_min(&mut curves.iter().flat_map(|c| c.mean.iter().copied()));
        let lo_band = positive_min(
            &mut curves
                .iter()
                .flat_map(|c| c.mean.iter().zip(&c.std).map(|(m, s)| m - s)),
        );
        let lo = lo_band.min(lo_mean);
        // at most 12 decades: plotters labels no ticks on a wider log axis, and values that
        // underflow towards 0 would stretch it without end; lower values sit on the floor
        y0 = (if y0 > 0.0 { y0 } else { lo }).max(y1 * 1e-12);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if y1 <= y0 {
        let pad = y0.abs().max(1.0) * 0.05;
        y0 -= pad;
        y1 += pad;
    }
    let root = BitMapBackend::new(path, (960, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut builder = ChartBuilder::on(&root);
    builder
        .margin(16)
        .x_label_area_size(if text { 40 } else { 8 })
        .y_label_area_size(if text { 70 } else { 8 });
    if text {
        builder.caption(title, ("sans-serif", 24));
    }
    let palette = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
    ];
    macro_rules! body {
        ($chart:expr) => {{
            let mut chart = $chart;
            let mut mesh = chart.configure_mesh();
            if text {
                mesh.x_desc(x_label)
                    .y_desc(y_label)
                    .label_style(("sans-serif", 14));
                if log_y {
                    mesh.y_label_formatter(&|v| format!("{v:.0e}"));
                }
            } else {
                mesh.disable_x_axis().disable_y_axis();
            }
            mesh.draw()?;
            for (k, c) in curves.iter().enumerate() {
                let col = palette[k % palette.len()];
                let floor = |m: f64| if log_y { m.max(y0) } else { m };
                let band: Vec<(f64, f64)> =
                    c.x.iter()
                        .zip(c.mean.iter().zip(&c.std))
                        .map(|(x, (m, s))| (*x, floor(m + s)))
                        .chain(
                            c.x.iter()
                                .zip(c.mean.iter().zip(&c.std))
                                .rev()
                                .map(|(x, (m, s))| (*x, floor(m - s))),
                        )
                        .collect();
                chart.draw_series(std::iter::once(Polygon::new(band, col.mix(0.2).filled())))?;
                let s = chart.draw_series(LineSeries::new(
                    c.x.iter().copied().zip(c.mean.iter().map(|m| floor(*m))),
                    col.stroke_width(2),
                ))?;
                if text {
                    s.label(c.label.clone()).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                    });
                }
            }
            if text && curves.len() > 1 {
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.8))
                    .border_style(BLACK)
                    .label_font(("sans-serif", 14))
                    .draw()?;
            }
        }};
    }
    if log_y {
        body!(builder.build_cartesian_2d(x0..x1, (y0..y1).log_scale())?);
    } else {
        body!(builder.build_cartesian_2d(x0..x1, y0..y1)?);
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// `embodied plot`: one PNG per metric of the given run folders into `out`
/// (default `<first run>/plots`); several folders are treated as seeds of one experiment.
pub fn plot_runs(run_dirs: &[PathBuf], out: Option<&Path>) -> Result<Vec<PathBuf>> {
    if run_dirs.is_empty() {
        bail!("plot: give at least one run folder");
    }
    let tables = run_dirs
        .iter()
        .map(|d| MetricsTable::read(d))
        .collect::<Result<Vec<_>>>()?;
    let out = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| run_dirs[0].join("plots"));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut written = Vec::new();
    let label = if tables.len() > 1 {
        format!("mean ± std over {} runs", tables.len())
    } else {
        "run".into()
    };
    for col in &tables[0].columns {
        let Some(curve) = aggregate(&tables, col, &label) else {
            continue;
        };
        let file = out.join(format!("{}.png", col.replace(['/', ' '], "_")));
        draw(&file, col, "step", col, &[curve], false)?;
        written.push(file);
    }
    if written.is_empty() {
        bail!(
            "plot: no column of {} has finite values",
            run_dirs[0].display()
        );
    }
    Ok(written)
}

/// The value maps of one diagnostics step (figures 3.7–3.9), one panel row of [`map_panels`].
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct MapSnapshot {
    /// Environment step.
    pub step: u64,
    /// Per critic, `grid × grid` row-major.
    pub q: Vec<Vec<f32>>,
    /// log(1 + visits), same layout.
    pub visitation: Vec<f32>,
}

/// Figures 3.7–3.9 as one PNG: a row per diagnostics step (at most 6, evenly spaced), a
/// column per critic's `E_a[Q]` map and a last column for the replay visitation; each map is
/// `grid × grid` row-major (row 0 at the top) and coloured on its own range.
pub fn map_panels(
    path: &Path,
    snapshots: &[MapSnapshot],
    grid: usize,
    axes: [&str; 2],
) -> Result<()> {
    if snapshots.is_empty() {
        bail!("map_panels: no snapshot");
    }
    let rows: Vec<&MapSnapshot> = if snapshots.len() <= 6 {
        snapshots.iter().collect()
    } else {
        (0..6)
            .map(|i| &snapshots[i * (snapshots.len() - 1) / 5])
            .collect()
    };
    let cols = rows[0].q.len() + 1;
    let (cell, label_h) = (4u32.max(200 / grid as u32), 22u32);
    let side = cell * grid as u32;
    let text = font_ready();
    let root = BitMapBackend::new(
        path,
        (
            cols as u32 * (side + 8) + 8,
            rows.len() as u32 * (side + label_h + 8) + 24,
        ),
    )
    .into_drawing_area();
    root.fill(&WHITE)?;
    if text {
        root.draw(&Text::new(
            format!(
                "E_a[Q(s, a)] per critic and replay visitation ({} ↑, {} →)",
                axes[1], axes[0]
            ),
            (8, 4),
            ("sans-serif", 14).into_font(),
        ))?;
    }
    for (r, snap) in rows.iter().enumerate() {
        let y0 = 24 + r as i32 * (side + label_h + 8) as i32;
        for c in 0..cols {
            let (title, values) = if c + 1 < cols {
                (format!("critic {c} @ {}", snap.step), &snap.q[c])
            } else {
                (format!("visits @ {}", snap.step), &snap.visitation)
            };
            let x0 = 8 + c as i32 * (side + 8) as i32;
            let (lo, hi) = values
                .iter()
                .filter(|v| v.is_finite())
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
                    (a.min(v), b.max(v))
                });
            let title = format!("{title} [{lo:.3}, {hi:.3}]");
            if text {
                root.draw(&Text::new(title, (x0, y0), ("sans-serif", 11).into_font()))?;
            }
            let rgb = crate::viz::heatmap_rgb(values, grid, grid);
            for i in 0..grid * grid {
                let (gy, gx) = ((i / grid) as i32, (i % grid) as i32);
                let (px, py) = (
                    x0 + gx * cell as i32,
                    y0 + label_h as i32 + gy * cell as i32,
                );
                let color = RGBColor(rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]);
                root.draw(&Rectangle::new(
                    [(px, py), (px + cell as i32, py + cell as i32)],
                    color.filled(),
                ))?;
            }
        }
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// One panel of [`gray_panels`], optionally with a name for every column (drawn upright
/// above it) and every row (drawn to its left).
pub struct GrayPanel {
    /// Heading above the panel.
    pub name: String,
    /// Cell values, row-major.
    pub values: Vec<f32>,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// One label per column, or none.
    pub columns: Vec<String>,
    /// One label per row, or none.
    pub rows: Vec<String>,
}

impl GrayPanel {
    /// An unlabelled panel.
    pub fn new(name: impl Into<String>, values: Vec<f32>, width: usize, height: usize) -> Self {
        GrayPanel {
            name: name.into(),
            values,
            width,
            height,
            columns: Vec::new(),
            rows: Vec::new(),
        }
    }

    /// The panel with its columns and rows named.
    pub fn labelled(mut self, columns: Vec<String>, rows: Vec<String>) -> Self {
        self.columns = columns;
        self.rows = rows;
        self
    }
}

/// Grey-level panels side by side in one PNG, each `height × width` row-major (row 0 at the
/// top) of brightness values in [0, 1] (0 black, 1 white): figure 4.4's mask (black =
/// masked) and figure B.2's latent histograms along a rollout.
pub fn gray_panels(path: &Path, title: &str, panels: &[GrayPanel]) -> Result<()> {
    if panels.is_empty() {
        bail!("gray_panels: no panel");
    }
    for p in panels {
        if p.values.len() != p.width * p.height {
            bail!(
                "gray_panels: panel {} has {} values for {}x{}",
                p.name,
                p.values.len(),
                p.width,
                p.height
            );
        }
        for (what, labels, n) in [("column", &p.columns, p.width), ("row", &p.rows, p.height)] {
            if !labels.is_empty() && labels.len() != n {
                bail!(
                    "gray_panels: panel {} has {} {what} labels for {n} {what}s",
                    p.name,
                    labels.len()
                );
            }
        }
    }
    const CHAR_W: u32 = 7;
    let cell = |p: &GrayPanel| (12u32).max(240 / p.width.max(p.height).max(1) as u32);
    // pixels the longest label of a row or column set needs (0 without labels)
    let extent = |labels: &[String]| match labels.iter().map(|l| l.chars().count()).max() {
        None | Some(0) => 0,
        Some(n) => CHAR_W * n as u32 + 6,
    };
    let row_w = |p: &GrayPanel| extent(&p.rows);
    let col_h = panels.iter().map(|p| extent(&p.columns)).max().unwrap_or(0);
    let label_h = 22u32;
    let width: u32 = (panels
        .iter()
        .map(|p| row_w(p) + cell(p) * p.width as u32 + 16)
        .sum::<u32>()
        + 8)
    .max(CHAR_W * title.chars().count() as u32 + 16);
    let height: u32 = panels
        .iter()
        .map(|p| cell(p) * p.height as u32)
        .max()
        .unwrap_or(0)
        + label_h
        + col_h
        + 32;
    let text = font_ready();
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&RGBColor(200, 200, 230))?;
    let font = |size: u32| ("sans-serif", size).into_font();
    if text {
        root.draw(&Text::new(title.to_string(), (8, 4), font(14)))?;
    }
    let mut x0 = 8i32;
    for p in panels {
        let c = cell(p) as i32;
        let gx0 = x0 + row_w(p) as i32;
        let y0 = 24 + (label_h + col_h) as i32;
        if text {
            root.draw(&Text::new(p.name.clone(), (x0, 24), font(11)))?;
            for (j, l) in p.columns.iter().enumerate() {
                // upright, reading bottom to top, ending just above its column
                let at = (gx0 + j as i32 * c + (c - 11) / 2, y0 - 4);
                root.draw(&Text::new(
                    l.clone(),
                    at,
                    font(11).transform(FontTransform::Rotate270),
                ))?;
            }
            for (i, l) in p.rows.iter().enumerate() {
                let at = (x0, y0 + i as i32 * c + (c - 11) / 2);
                root.draw(&Text::new(l.clone(), at, font(11)))?;
            }
        }
        for (i, v) in p.values.iter().enumerate() {
            let (gy, gx) = ((i / p.width) as i32, (i % p.width) as i32);
            let g = (v.clamp(0.0, 1.0) * 255.0).round() as u8;
            root.draw(&Rectangle::new(
                [
                    (gx0 + gx * c, y0 + gy * c),
                    (gx0 + (gx + 1) * c, y0 + (gy + 1) * c),
                ],
                RGBColor(g, g, g).filled(),
            ))?;
        }
        x0 = gx0 + c * p.width as i32 + 16;
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// One path of [`paths_panels`].
pub struct PathTrack<'a> {
    /// Legend label (drawn at the end marker).
    pub name: &'a str,
    /// Colour.
    pub rgba: [u8; 4],
    /// Dashed (objects) or dotted (the end effector).
    pub dashed: bool,
    /// Positions, one per step.
    pub points: &'a [[f32; 3]],
}

/// Figure 4.6 as one PNG: a rollout's paths seen from above (x →, y ↑) and from the side
/// (x →, z ↑), objects dashed and the end effector dotted, with a labelled marker where each
/// ended.
pub fn paths_panels(path: &Path, title: &str, tracks: &[PathTrack]) -> Result<()> {
    if tracks.iter().all(|t| t.points.is_empty()) {
        bail!("paths {}: nothing to draw", path.display());
    }
    let text = font_ready();
    let root = BitMapBackend::new(path, (1200, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = if text {
        root.titled(title, ("sans-serif", 20))?
    } else {
        root
    };
    let (left, right) = root.split_horizontally(600);
    for (area, axis, names) in [
        (left, 1, ("x (m)", "y (m)")),
        (right, 2, ("x (m)", "z (m)")),
    ] {
        let range = |i: usize| {
            let vals = tracks
                .iter()
                .flat_map(|t| t.points.iter().map(move |p| p[i] as f64));
            let (lo, hi) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
            let pad = ((hi - lo) * 0.08).max(0.02);
            (lo - pad)..(hi + pad)
        };
        let mut builder = ChartBuilder::on(&area);
        builder
            .margin(16)
            .x_label_area_size(if text { 36 } else { 8 })
            .y_label_area_size(if text { 56 } else { 8 });
        let mut chart = builder.build_cartesian_2d(range(0), range(axis))?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.x_desc(names.0).y_desc(names.1);
        } else {
            mesh.disable_x_mesh().disable_y_mesh();
        }
        mesh.draw()?;
        for t in tracks {
            let c = RGBColor(t.rgba[0], t.rgba[1], t.rgba[2]);
            let pts: Vec<(f64, f64)> = t
                .points
                .iter()
                .map(|p| (p[0] as f64, p[axis] as f64))
                .collect();
            if t.dashed {
                chart.draw_series(DashedLineSeries::new(pts.clone(), 8, 5, c.stroke_width(2)))?;
            } else {
                chart.draw_series(pts.iter().map(|&p| Circle::new(p, 2, c.filled())))?;
            }
            if let Some(&end) = pts.last() {
                chart.draw_series([Circle::new(end, 6, c.filled())])?;
                if text {
                    chart.draw_series([Text::new(
                        t.name.to_string(),
                        end,
                        ("sans-serif", 13).into_font(),
                    )])?;
                }
            }
        }
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(steps: &[u64], v: &[f64]) -> MetricsTable {
        MetricsTable {
            columns: vec!["r".into()],
            steps: steps.to_vec(),
            wall_time: vec![0.0; steps.len()],
            values: vec![v.to_vec()],
        }
    }

    #[test]
    fn aggregate_takes_mean_and_population_std_on_common_steps() {
        let a = table(&[1, 2, 3], &[1.0, 2.0, 3.0]);
        let b = table(&[1, 2], &[3.0, 4.0]);
        let c = aggregate(&[a, b], "r", "x").unwrap();
        assert_eq!(c.x, vec![1.0, 2.0]);
        assert_eq!(c.mean, vec![2.0, 3.0]);
        assert_eq!(c.std, vec![1.0, 1.0]);
    }

    #[test]
    fn draws_a_png() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.png");
        let c = aggregate(&[table(&[1, 2, 3], &[1.0, 0.5, 0.2])], "r", "x").unwrap();
        draw(&p, "t", "step", "r", &[c], true).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        let g = dir.path().join("g.png");
        let panel = |v: Vec<f32>| GrayPanel::new("m", v, 2, 2);
        gray_panels(&g, "t", &[panel(vec![0.0, 1.0, 1.0, 0.0])]).unwrap();
        assert_eq!(&std::fs::read(&g).unwrap()[1..4], b"PNG");
        assert!(gray_panels(&g, "t", &[panel(vec![0.0])]).is_err());
        let names = |n: usize| (0..n).map(|i| format!("x{i}")).collect::<Vec<_>>();
        let labelled = panel(vec![0.0; 4]).labelled(names(2), names(2));
        gray_panels(&g, "t", &[labelled]).unwrap();
        // a label per column and per row, or none
        let short = panel(vec![0.0; 4]).labelled(names(3), Vec::new());
        assert!(gray_panels(&g, "t", &[short]).is_err());
    }
}
