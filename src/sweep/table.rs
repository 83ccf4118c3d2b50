//! `embodied table SWEEP_DIR`: mean ± std over seeds of every run's `summary.json` numbers,
//! grouped by chosen grid keys, as markdown and CSV, and the learning curves per group as PNG.
//!
//! A summary is read as its numeric leaves under dotted paths (`dynamics_model.final_eval_loss`,
//! `methods.TD(0).final_rmse_mean`, records in lists by index: `seeds.0.first_solved_step`);
//! booleans count 0/1; strings, nulls, lists of plain values and the `config` snapshot are
//! left out. A `--metric` pattern may hold `*`: when each run matches it once
//! (`methods.*.final_rmse_mean` with one method per run) the matches share one column.
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use super::{Manifest, State};
use crate::plot::mean_std;
use crate::run::MetricsTable;

/// What `embodied table` makes.
#[derive(Debug, Clone)]
pub struct Table {
    /// Group keys (the columns before the metrics).
    pub by: Vec<String>,
    /// Metric columns.
    pub metrics: Vec<String>,
    /// One row per group, in the manifest's order.
    pub rows: Vec<Row>,
    /// Runs left out because they are not finished (folder, state).
    pub missing: Vec<(PathBuf, State)>,
}

/// One group's row.
#[derive(Debug, Clone)]
pub struct Row {
    /// The group's value of each key (as the spec wrote it, strings unquoted).
    pub key: Vec<String>,
    /// Its run folders.
    pub runs: Vec<PathBuf>,
    /// Per metric: the values over the group's runs that have it.
    pub values: Vec<Vec<f64>>,
}

/// Builds the table of the sweep in `dir`.
pub fn build(dir: &Path, by: &[String], patterns: &[String]) -> Result<Table> {
    let m = Manifest::read(dir)?;
    let by: Vec<String> = if by.is_empty() {
        m.group_by.clone()
    } else {
        by.to_vec()
    };
    for k in &by {
        if k != "seed" && k != "cell" && !m.keys.contains(k) {
            bail!(
                "--by {k}: not a key of this sweep (its keys: {}, and cell, seed)",
                if m.keys.is_empty() {
                    "none".into()
                } else {
                    m.keys.join(", ")
                }
            );
        }
    }
    let mut groups: Vec<(Vec<String>, Vec<(PathBuf, BTreeMap<String, f64>)>)> = Vec::new();
    let mut missing = Vec::new();
    for r in &m.runs {
        // the folder's place inside the sweep, so a sweep folder that moved still reads
        let run_dir = dir.join(&r.cell).join(format!("seed_{}", r.seed));
        let state = super::folder_state(&run_dir);
        let summary = run_dir.join("summary.json");
        if !state.done() || !summary.is_file() {
            missing.push((run_dir, state));
            continue;
        }
        let text = std::fs::read_to_string(&summary)
            .with_context(|| format!("cannot read {}", summary.display()))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("{}: not JSON", summary.display()))?;
        let mut leaves = BTreeMap::new();
        flatten(&v, "", &mut leaves);
        let key: Vec<String> = by
            .iter()
            .map(|k| {
                if k == "seed" {
                    r.seed.to_string()
                } else if k == "cell" {
                    r.cell.clone()
                } else {
                    r.overrides
                        .get(k)
                        .map_or("-".into(), |v| v.trim_matches('"').to_string())
                }
            })
            .collect();
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, runs)) => runs.push((run_dir, leaves)),
            None => groups.push((key, vec![(run_dir, leaves)])),
        }
    }
    // columns: each pattern's matches, a shared column where every run matches it at most once
    // a column is a leaf's name, or a pattern whose one match per run fills it (`shared`)
    let mut metrics: Vec<String> = Vec::new();
    let mut shared_column: Vec<bool> = Vec::new();
    let all_leaves: Vec<String> = {
        let mut seen = Vec::new();
        for (_, runs) in &groups {
            for (_, l) in runs {
                for k in l.keys() {
                    if !seen.contains(k) {
                        seen.push(k.clone());
                    }
                }
            }
        }
        seen
    };
    let patterns: Vec<String> = if patterns.is_empty() {
        vec!["*".into()]
    } else {
        patterns.to_vec()
    };
    for p in &patterns {
        let matched: Vec<&String> = all_leaves.iter().filter(|k| glob(p, k)).collect();
        if matched.is_empty() {
            bail!(
                "--metric {p}: no summary.json number matches it (there are: {})",
                all_leaves.join(", ")
            );
        }
        let shared = p.contains('*')
            && matched.len() > 1
            && groups.iter().all(|(_, runs)| {
                runs.iter()
                    .all(|(_, l)| l.keys().filter(|k| glob(p, k)).count() <= 1)
            });
        if shared {
            metrics.push(p.clone());
            shared_column.push(true);
        } else {
            for k in matched {
                if !metrics.contains(k) {
                    metrics.push(k.clone());
                    shared_column.push(false);
                }
            }
        }
    }
    let rows = groups
        .into_iter()
        .map(|(key, runs)| Row {
            key,
            values: metrics
                .iter()
                .zip(&shared_column)
                .map(|(m, &shared)| {
                    let value = |l: &BTreeMap<String, f64>| match shared {
                        true => l.iter().find(|(k, _)| glob(m, k)).map(|(_, v)| *v),
                        false => l.get(m).copied(),
                    };
                    runs.iter().filter_map(|(_, l)| value(l)).collect()
                })
                .collect(),
            runs: runs.into_iter().map(|(d, _)| d).collect(),
        })
        .collect();
    Ok(Table {
        by,
        metrics,
        rows,
        missing,
    })
}

/// The numeric leaves of a summary under dotted paths.
fn flatten(v: &serde_json::Value, prefix: &str, out: &mut BTreeMap<String, f64>) {
    match v {
        serde_json::Value::Object(map) => {
            for (k, v) in map {
                if prefix.is_empty() && k == "config" {
                    continue;
                }
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(v, &key, out);
            }
        }
        // lists of records (bbac's per-seed reports) by index; lists of plain numbers are
        // per-seed copies of numbers the summary also aggregates, and are left out
        serde_json::Value::Array(items) => {
            for (i, v) in items.iter().enumerate().filter(|(_, v)| v.is_object()) {
                flatten(v, &format!("{prefix}.{i}"), out);
            }
        }
        serde_json::Value::Number(n) => {
            if let Some(x) = n.as_f64() {
                out.insert(prefix.into(), x);
            }
        }
        serde_json::Value::Bool(b) => {
            out.insert(prefix.into(), if *b { 1.0 } else { 0.0 });
        }
        _ => {}
    }
}

/// `*` matches any run of characters (dots included); everything else literally.
pub fn glob(pattern: &str, text: &str) -> bool {
    let parts: Vec<&str> = pattern.split('*').collect();
    if parts.len() == 1 {
        return pattern == text;
    }
    let (first, last) = (parts[0], parts[parts.len() - 1]);
    if !text.starts_with(first) || text.len() < first.len() + last.len() || !text.ends_with(last) {
        return false;
    }
    let mut rest = &text[first.len()..text.len() - last.len()];
    for mid in &parts[1..parts.len() - 1] {
        match rest.find(mid) {
            Some(i) => rest = &rest[i + mid.len()..],
            None => return false,
        }
    }
    true
}

/// Four significant digits, without exponent for everyday magnitudes.
pub fn num(x: f64) -> String {
    if !x.is_finite() {
        return x.to_string();
    }
    let a = x.abs();
    if a != 0.0 && !(1e-3..1e6).contains(&a) {
        return format!("{x:.3e}");
    }
    if x.fract() == 0.0 {
        return format!("{x:.0}");
    }
    let decimals = if a == 0.0 {
        0
    } else {
        (3 - a.log10().floor() as i32).max(0) as usize
    };
    format!("{x:.decimals$}")
}

impl Table {
    /// Markdown: one row per group, `mean ± std` per metric and the number of seeds.
    pub fn markdown(&self) -> String {
        let mut t = String::new();
        let head: Vec<String> = self
            .by
            .iter()
            .cloned()
            .chain(["seeds".into()])
            .chain(self.metrics.iter().cloned())
            .collect();
        let _ = writeln!(t, "| {} |", head.join(" | "));
        let _ = writeln!(t, "|{}", "---|".repeat(head.len()));
        for r in &self.rows {
            let cells: Vec<String> = r
                .key
                .iter()
                .cloned()
                .chain([r.runs.len().to_string()])
                .chain(r.values.iter().map(|v| {
                    if v.is_empty() {
                        "-".into()
                    } else {
                        let (m, s) = mean_std(v);
                        format!("{} ± {}", num(m), num(s))
                    }
                }))
                .collect();
            let _ = writeln!(t, "| {} |", cells.join(" | "));
        }
        let _ = writeln!(t, "\nmean ± std (population) over seeds.");
        if !self.missing.is_empty() {
            let _ = writeln!(t, "{} runs not finished, left out.", self.missing.len());
        }
        t
    }

    /// CSV, one line per (group, metric): `<keys>,metric,n,mean,std,min,max`.
    pub fn csv(&self) -> Result<String> {
        let mut w = csv::Writer::from_writer(Vec::new());
        let mut head = self.by.clone();
        head.extend(["metric", "n", "mean", "std", "min", "max"].map(String::from));
        w.write_record(&head)?;
        for r in &self.rows {
            for (metric, v) in self.metrics.iter().zip(&r.values) {
                if v.is_empty() {
                    continue;
                }
                let (m, s) = mean_std(v);
                let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let mut rec = r.key.clone();
                rec.extend([metric.clone(), v.len().to_string()]);
                rec.extend([m, s, lo, hi].map(|x| x.to_string()));
                w.write_record(&rec)?;
            }
        }
        Ok(String::from_utf8(w.into_inner()?)?)
    }

    /// One PNG per group with the `metrics.csv` columns matching `curve` (default: the `eval/`
    /// columns, else the first), mean ± std over its seeds, and `curves.png` with every group
    /// on the first of them. Returns the files written.
    pub fn plots(&self, out: &Path, curve: Option<&str>) -> Result<Vec<PathBuf>> {
        let mut written = Vec::new();
        let mut first_column: Option<String> = None;
        let mut all = Vec::new();
        std::fs::create_dir_all(out)?;
        for r in &self.rows {
            let tables: Vec<MetricsTable> = r.runs.iter().flat_map(|d| metrics_tables(d)).collect();
            let Some(t0) = tables.first() else { continue };
            let pattern = curve.map(String::from).unwrap_or_else(|| {
                if t0.columns.iter().any(|c| c.starts_with("eval/")) {
                    "eval/*".into()
                } else {
                    t0.columns.first().cloned().unwrap_or_default()
                }
            });
            let columns: Vec<&String> = t0.columns.iter().filter(|c| glob(&pattern, c)).collect();
            let label = self.label(r);
            let curves: Vec<_> = columns
                .iter()
                .filter_map(|c| crate::plot::aggregate(&tables, c, c))
                .collect();
            if curves.is_empty() {
                continue;
            }
            let col = first_column
                .get_or_insert_with(|| columns[0].clone())
                .clone();
            // this group's curve of that column, relabelled by the group for curves.png
            let of_col = match curves.iter().find(|c| c.label == col) {
                Some(c) => Some(crate::plot::Curve {
                    label: label.clone(),
                    ..c.clone()
                }),
                None => crate::plot::aggregate(&tables, &col, &label),
            };
            all.extend(of_col);
            let file = out.join(format!("{}.png", super::cell_name(&self.pairs(r))));
            let title = format!("{label} ({} seeds)", r.runs.len());
            let y = if columns.len() == 1 {
                columns[0].as_str()
            } else {
                pattern.as_str()
            };
            crate::plot::draw(&file, &title, "step", y, &curves, false)?;
            written.push(file);
        }
        if let (Some(col), false) = (first_column, all.is_empty()) {
            let file = out.join("curves.png");
            crate::plot::draw(&file, &col, "step", &col, &all, false)?;
            written.push(file);
        }
        Ok(written)
    }

    fn pairs(&self, r: &Row) -> Vec<(String, String)> {
        self.by.iter().cloned().zip(r.key.iter().cloned()).collect()
    }

    fn label(&self, r: &Row) -> String {
        if self.by.is_empty() {
            return "all runs".into();
        }
        self.pairs(r)
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// A run's `metrics.csv`, or those of its subfolders (bbac keeps one per seed, `seed<k>/`).
fn metrics_tables(run_dir: &Path) -> Vec<MetricsTable> {
    if let Ok(t) = MetricsTable::read(&run_dir.join("metrics.csv")) {
        return vec![t];
    }
    let mut subs: Vec<PathBuf> = std::fs::read_dir(run_dir)
        .map(|it| {
            it.flatten()
                .map(|e| e.path())
                .filter(|p| p.join("metrics.csv").is_file())
                .collect()
        })
        .unwrap_or_default();
    subs.sort();
    subs.iter()
        .filter_map(|p| MetricsTable::read(p).ok())
        .collect()
}

/// `embodied table`: builds the table, writes `table.md`, `table.csv` and the plots into
/// `out` (default: the sweep folder), and returns the markdown.
pub fn write(
    dir: &Path,
    by: &[String],
    metrics: &[String],
    curve: Option<&str>,
    out: Option<&Path>,
) -> Result<String> {
    let t = build(dir, by, metrics)?;
    if t.rows.is_empty() {
        bail!(
            "{}: no finished run yet ({} not finished); `embodied sweep status` shows them",
            dir.display(),
            t.missing.len()
        );
    }
    let out = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| dir.to_path_buf());
    std::fs::create_dir_all(&out)?;
    let md = t.markdown();
    crate::run::write_atomic(&out.join("table.md"), md.as_bytes())?;
    crate::run::write_atomic(&out.join("table.csv"), t.csv()?.as_bytes())?;
    let plots = t.plots(&out.join("plots"), curve)?;
    let mut text = md;
    let _ = writeln!(
        text,
        "\nwritten: {}, {}",
        out.join("table.md").display(),
        out.join("table.csv").display()
    );
    for p in plots {
        let _ = writeln!(text, "plot: {}", p.display());
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn glob_matches_stars_across_dots() {
        assert!(glob(
            "methods.*.final_rmse_mean",
            "methods.TD(0).final_rmse_mean"
        ));
        assert!(!glob(
            "methods.*.final_rmse_mean",
            "methods.TD(0).final_rmse_std"
        ));
        assert!(glob("*", "a.b"));
        assert!(glob("a*b*c", "a-b-b-c"));
        assert!(!glob("ab*ba", "aba"));
        assert!(glob("wall_time_s", "wall_time_s"));
    }

    #[test]
    fn num_keeps_four_significant_digits() {
        assert_eq!(num(64.91910336), "64.92");
        assert_eq!(num(0.123456), "0.1235");
        assert_eq!(num(12345.6), "12346");
        assert_eq!(num(0.0), "0");
        assert_eq!(num(300.0), "300");
        assert_eq!(num(2.5e-5), "2.500e-5");
    }

    /// A sweep folder by hand: two cells × two seeds with known summaries, one run unfinished.
    #[test]
    fn groups_and_aggregates_a_hand_made_sweep() {
        let d = tempfile::tempdir().unwrap();
        let mut runs = Vec::new();
        let values = [
            ("a", 0, 1.0, true),
            ("a", 1, 3.0, false),
            ("b", 0, 10.0, true),
            ("b", 1, f64::NAN, false),
        ];
        for (cell, seed, x, solved) in values {
            let dir = d.path().join(cell).join(format!("seed_{seed}"));
            std::fs::create_dir_all(&dir).unwrap();
            if x.is_finite() {
                std::fs::write(
                    dir.join("summary.json"),
                    format!(
                        "{{\"score\": {x}, \"solved\": {solved}, \"methods\": {{\"m{cell}\": {{\"rmse\": {}}}}}, \"config\": {{\"lr\": 1}}, \"name\": \"x\", \"seeds\": [1, 2], \"per\": [{{\"r\": {x}}}]}}",
                        2.0 * x
                    ),
                )
                .unwrap();
                std::fs::write(dir.join(super::super::EXIT_FILE), "0").unwrap();
                std::fs::write(
                    dir.join("metrics.csv"),
                    format!(
                        "step,wall_time,eval/return\n0,0.1,{x}\n10,0.2,{}\n",
                        x + 1.0
                    ),
                )
                .unwrap();
            }
            runs.push(super::super::RunPlan {
                cell: cell.into(),
                overrides: [("algo".to_string(), format!("\"{cell}\""))].into(),
                seed,
                dir,
                args: vec![],
                state: State::Pending,
            });
        }
        let m = Manifest {
            spec: "s.toml".into(),
            binary: "bin".into(),
            config: "c.toml".into(),
            backend: "local".into(),
            keys: vec!["algo".into()],
            group_by: vec!["algo".into()],
            runs,
            scheduler: serde_json::Value::Null,
        };
        std::fs::write(
            d.path().join(super::super::MANIFEST),
            serde_json::to_string(&m).unwrap(),
        )
        .unwrap();
        let t = build(
            d.path(),
            &[],
            &["score".into(), "solved".into(), "methods.*.rmse".into()],
        )
        .unwrap();
        assert_eq!(t.metrics, ["score", "solved", "methods.*.rmse"]);
        assert_eq!(t.rows.len(), 2);
        assert_eq!(t.rows[0].key, ["a"]);
        assert_eq!(
            t.rows[0].values,
            [vec![1.0, 3.0], vec![1.0, 0.0], vec![2.0, 6.0]]
        );
        assert_eq!(t.rows[1].values, [vec![10.0], vec![1.0], vec![20.0]]);
        assert_eq!(t.missing.len(), 1);
        let md = t.markdown();
        // a: mean 2, population std 1; solved 0.5 ± 0.5
        assert!(
            md.contains("| a | 2 | 2 ± 1 | 0.5000 ± 0.5000 | 4 ± 2 |"),
            "{md}"
        );
        assert!(md.contains("| b | 1 | 10 ± 0 |"), "{md}");
        let csv = t.csv().unwrap();
        assert!(csv.contains("a,score,2,2,1,1,3\n"), "{csv}");
        // every leaf by default, records in lists by index, without the config snapshot,
        // strings or lists of numbers
        let all = build(d.path(), &[], &[]).unwrap();
        assert_eq!(
            all.metrics,
            [
                "methods.ma.rmse",
                "per.0.r",
                "score",
                "solved",
                "methods.mb.rmse"
            ]
        );
        // by seed instead
        let by_seed = build(d.path(), &["seed".into()], &["score".into()]).unwrap();
        assert_eq!(by_seed.rows[0].values, [vec![1.0, 10.0]]);
        let e = build(d.path(), &["lr".into()], &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("--by lr") && e.contains("algo"), "{e}");
        let e = build(d.path(), &[], &["nope".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("--metric nope") && e.contains("score"), "{e}");
        let plots = t.plots(&d.path().join("plots"), None).unwrap();
        assert_eq!(plots.len(), 3, "{plots:?}");
        assert!(plots.iter().all(|p| p.is_file()));
    }
}
