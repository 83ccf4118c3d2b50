//! `apes report DIR...`: tables 4.2 (CorridorMaze columns), 4.3 and 4.4 as markdown and CSV
//! from run folders (BC runs give 4.3, transfer runs 4.2 and 4.4), with the thesis' numbers
//! beside the measured ones.
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::bc::{BcSummary, PriorSummary};
use super::transfer::TransferSummary;

/// Table 4.3 of the thesis: (prior, CorridorMaze ρ(m) and KL(πH ‖ πH0), CubeStack's).
pub const TABLE_4_3: [(&str, [f64; 2], [f64; 2]); 5] = [
    ("s", [0.04, 0.81], [0.03, 0.75]),
    ("h1", [0.05, 0.22], [0.05, 0.65]),
    ("h10", [0.50, 0.12], [0.50, 0.49]),
    ("h20", [1.00, 0.11], [1.00, 0.47]),
    ("apes", [0.05, 0.20], [0.10, 0.50]),
];

/// Tables 4.2 and 4.4 of the thesis: (variant, CorridorMaze Nc = 2 sparse, CorridorMaze Nc = 4
/// semi-sparse, CubeStack Nc = 4 sparse where table 4.2 has it).
pub const TABLE_4_2_4_4: [(&str, f64, f64, Option<f64>); 10] = [
    ("apes", 0.90, 6.70, Some(3.30)),
    ("h1", 0.80, 6.33, Some(3.13)),
    ("h10", 0.25, 4.12, Some(1.25)),
    ("h20", 0.15, 3.79, Some(1.10)),
    ("s", 0.00, 2.96, Some(2.05)),
    ("no_prior", 0.00, 2.30, Some(0.00)),
    ("sac_hier_rec", 0.00, 0.07, Some(0.01)),
    ("sac_rec", 0.00, 0.08, Some(0.01)),
    ("h1_kl_a", 0.75, 5.65, None),
    ("h1_flat", 0.06, 4.42, None),
];

/// Table 4.3's (ρ(m), KL) for `prior` in the env `env`.
fn thesis_4_3(env: &str, prior: &str) -> Option<[f64; 2]> {
    let (_, corridor, cubes) = TABLE_4_3.iter().find(|(t, _, _)| *t == prior)?;
    match env {
        "CorridorMaze" => Some(*corridor),
        "CubeStack" => Some(*cubes),
        _ => None,
    }
}

/// Table 4.2 / 4.4's return for `variant` on the transfer task of `env` whose maximum is
/// `max_return` (CorridorMaze: 1 on Nc = 2 sparse, 8 on Nc = 4 semi-sparse).
fn thesis_4_2(env: &str, max_return: f64, variant: &str) -> Option<f64> {
    let (_, sparse2, semi4, cubes) = TABLE_4_2_4_4.iter().find(|(v, ..)| *v == variant)?;
    match env {
        "CorridorMaze" if max_return <= 1.0 => Some(*sparse2),
        "CorridorMaze" => Some(*semi4),
        "CubeStack" => *cubes,
        _ => None,
    }
}

/// Reads every `summary.json` under `dirs` (a run folder or a folder of them) and writes
/// `tables.md`, `table_4_3.csv` and `table_4_2.csv` into `out`; returns the markdown.
pub fn report(dirs: &[PathBuf], out: &Path) -> Result<String> {
    let mut bc = Vec::new();
    let mut rl = Vec::new();
    let mut files = Vec::new();
    for d in dirs {
        collect(d, &mut files)?;
    }
    for f in &files {
        let text =
            std::fs::read_to_string(f).with_context(|| format!("cannot read {}", f.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("{}: not JSON", f.display()))?;
        match v.get("experiment").and_then(|e| e.as_str()) {
            Some("apes_bc") => bc.push((f.clone(), serde_json::from_value::<BcSummary>(v)?)),
            Some("apes_transfer") => {
                rl.push((f.clone(), serde_json::from_value::<TransferSummary>(v)?))
            }
            _ => {}
        }
    }
    std::fs::create_dir_all(out)?;
    let mut md = String::from("# APES\n\n## Table 4.3: priors after BC\n\n");
    md += "ρ(m) and KL(πH‖πH0) of the best seed's exported prior, then mean ± std over every \
           BC seed of the run.\n\n";
    md += "| env | prior | ρ(m) | KL(πH‖πH0) | ρ(m) over seeds | KL over seeds | seeds | thesis ρ / KL | BC run |\n|---|---|---|---|---|---|---|---|---|\n";
    let mut csv = String::from(
        "env,prior,rho_m,kl_h_h0,thesis_rho_m,thesis_kl,run,rho_m_mean,rho_m_std,kl_mean,kl_std,n_seeds\n",
    );
    for (f, s) in &bc {
        // table 4.3's priors first, then the action-level ones (their KL is over actions)
        let mut names: Vec<&String> = s.priors.keys().collect();
        names.sort_by_key(|n| {
            TABLE_4_3
                .iter()
                .position(|(t, _, _)| t == n)
                .unwrap_or(usize::MAX)
        });
        for name in names {
            let p = &s.priors[name];
            let (th_md, th_csv) = match thesis_4_3(&s.env, name) {
                Some([rho, kl]) => (format!("{rho:.2} / {kl:.2}"), format!("{rho},{kl}")),
                None => ("- (KL over actions)".to_string(), ",".to_string()),
            };
            let over_seeds = |get: fn(&PriorSummary) -> f64| {
                let v: Vec<f64> = s
                    .seeds
                    .iter()
                    .filter_map(|seed| seed.priors.get(name).map(get))
                    .collect();
                (crate::plot::mean_std(&v), v.len())
            };
            let (((rho_mean, rho_std), n), ((kl_mean, kl_std), _)) =
                (over_seeds(|p| p.rho_m), over_seeds(|p| p.kl_h_h0));
            md += &format!(
                "| {} | {name} | {:.2} | {:.3} | {rho_mean:.3} ± {rho_std:.3} | {kl_mean:.3} ± {kl_std:.3} | {n} | {th_md} | {} |\n",
                s.env,
                p.rho_m,
                p.kl_h_h0,
                f.display()
            );
            csv += &format!(
                "{},{name},{},{},{th_csv},{},{rho_mean},{rho_std},{kl_mean},{kl_std},{n}\n",
                s.env,
                p.rho_m,
                p.kl_h_h0,
                f.display()
            );
        }
    }
    for (f, s) in &bc {
        // the BC targets: π at the source task's maximum (CorridorMaze), ≥ 0.8× the expert
        let returns: Vec<f64> = s.seeds.iter().map(|seed| seed.policy_return).collect();
        let listed: Vec<String> = returns.iter().map(|r| format!("{r:.2}")).collect();
        let (mean, _) = crate::plot::mean_std(&returns);
        md += &format!(
            "\nπ's greedy return on {}'s source task, per seed: {} (mean {mean:.2}, {:.2}× the \
             expert's {:.2}; {})\n",
            s.env,
            listed.join(", "),
            mean / s.expert_return,
            s.expert_return,
            f.display()
        );
    }
    std::fs::write(out.join("table_4_3.csv"), &csv)?;
    let mut figures = String::new();
    for (k, (f, s)) in bc.iter().enumerate() {
        // figure 4.4 from the best seed's exported APES prior
        let prior = f.with_file_name("priors").join("apes");
        if !prior.join("manifest.toml").is_file() {
            continue;
        }
        let m = crate::apes::export::read_manifest(&prior)?;
        let png = out.join(format!("figure_4_4_{}_{k}.png", s.env));
        let title = format!("APES mask, {} (BC seed {})", s.env, m.seed);
        let a_dim = m.action_box.dim();
        super::mask_png(&png, &title, &s.env, &m.mask, &m.model.inputs.prior, a_dim)?;
        figures += &format!("- {}: {}\n", png.display(), prior.display());
    }
    if !figures.is_empty() {
        md += &format!("\nFigure 4.4 (the learned masks):\n\n{figures}");
    }
    md += "\n## Tables 4.2 and 4.4: transfer return (mean ± std over seeds)\n\n";
    md += "| env | variant | task | return | seeds | env steps | thesis | run |\n|---|---|---|---|---|---|---|---|\n";
    let mut csv = String::from(
        "env,variant,max_return,return_mean,return_std,n_seeds,env_steps,thesis,run\n",
    );
    let mut groups = seed_groups(&rl);
    // table 4.2 / 4.4's row order within each env and task
    groups.sort_by_key(|g| {
        let row = TABLE_4_2_4_4
            .iter()
            .position(|(v, ..)| *v == g.summary.variant);
        let s = g.summary;
        (
            s.env.clone(),
            s.max_return.to_bits(),
            row.unwrap_or(usize::MAX),
        )
    });
    for g in groups {
        let s = g.summary;
        let thesis = thesis_4_2(&s.env, s.max_return, &s.variant);
        let th = thesis
            .map(|t| format!("{t:.2}"))
            .unwrap_or_else(|| "-".into());
        // the csv row carries every number as it is; the markdown row rounds two of them
        let row = [
            s.env.to_string(),
            s.variant.to_string(),
            s.max_return.to_string(),
            g.mean.to_string(),
            g.std.to_string(),
            g.n_seeds.to_string(),
            s.env_steps.to_string(),
            th,
            g.run.display().to_string(),
        ];
        csv += &(row.join(",") + "\n");
        md += &format!(
            "| {} | {} | max {} | {:.2} ± {:.2} | {} | {} | {} | {} |\n",
            row[0], row[1], row[2], g.mean, g.std, row[5], row[6], row[7], row[8]
        );
    }
    std::fs::write(out.join("table_4_2.csv"), &csv)?;
    std::fs::write(out.join("tables.md"), &md)?;
    Ok(md)
}

/// One row of tables 4.2/4.4: the transfer runs of one variant on one task at one budget,
/// pooled over their seeds (a sweep writes one run folder per seed).
struct SeedGroup<'a> {
    summary: &'a TransferSummary,
    mean: f64,
    std: f64,
    n_seeds: usize,
    /// The one run's `summary.json`, or the cell folder that holds the group's.
    run: PathBuf,
}

/// Pools the one-seed runs of a sweep cell (`<cell>/seed_<k>/summary.json`) that agree on env,
/// variant, task (its maximum return), prior and env steps: mean ± std over every seed's final
/// return, as one multi-seed run reports them. Runs outside such folders stay rows of their
/// own, since nothing in a summary tells two configurations of a variant apart.
fn seed_groups(rl: &[(PathBuf, TransferSummary)]) -> Vec<SeedGroup<'_>> {
    let key = |(f, s): &(PathBuf, TransferSummary)| {
        let run = f.parent().unwrap_or(Path::new(""));
        let in_cell = run
            .file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with("seed_"));
        // the cell folder, or the run's own summary (a group of one)
        let scope = match (in_cell, run.parent()) {
            (true, Some(cell)) => cell.to_path_buf(),
            _ => f.clone(),
        };
        (
            scope,
            s.env.clone(),
            s.variant.clone(),
            s.max_return.to_bits(),
            s.prior.clone(),
            s.env_steps,
        )
    };
    let mut groups: Vec<(_, Vec<&(PathBuf, TransferSummary)>)> = Vec::new();
    for r in rl {
        let k = key(r);
        match groups.iter_mut().find(|(g, _)| *g == k) {
            Some((_, members)) => members.push(r),
            None => groups.push((k, vec![r])),
        }
    }
    groups
        .into_iter()
        .map(|((scope, ..), members)| {
            let returns: Vec<f64> = members
                .iter()
                .flat_map(|(_, s)| s.returns.clone())
                .collect();
            let (mean, std) = crate::plot::mean_std(&returns);
            let run = match members.len() {
                1 => members[0].0.clone(),
                _ => scope,
            };
            SeedGroup {
                summary: &members[0].1,
                mean,
                std,
                n_seeds: returns.len(),
                run,
            }
        })
        .collect()
}

fn collect(d: &Path, files: &mut Vec<PathBuf>) -> Result<()> {
    let s = d.join("summary.json");
    if s.is_file() {
        files.push(s);
        return Ok(());
    }
    let entries = std::fs::read_dir(d)
        .with_context(|| format!("report: {} is not a run folder", d.display()))?;
    let mut subs: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    subs.sort();
    for p in subs {
        if p.join("summary.json").is_file() {
            files.push(p.join("summary.json"));
        } else if p
            .file_name()
            .is_some_and(|n| !n.to_string_lossy().starts_with("seed_"))
        {
            collect(&p, files)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn transfer(variant: &str, returns: &[f64]) -> TransferSummary {
        let (return_mean, return_std) = crate::plot::mean_std(returns);
        TransferSummary {
            experiment: "apes_transfer".into(),
            variant: variant.into(),
            env: "CorridorMaze".into(),
            prior: "priors/apes".into(),
            return_mean,
            return_std,
            n_seeds: returns.len(),
            returns: returns.to_vec(),
            env_steps: 30_000,
            updates: 373,
            expert_return: 8.0,
            max_return: 8.0,
            wall_time_s: 1.0,
        }
    }

    /// A sweep cell's one-seed folders make one row whose mean and std are over all their
    /// seeds (std over {0, 4, 8} is √(32/3)); another variant, another cell of the same variant
    /// and runs outside cells stay rows of their own, a lone run with its own numbers and path.
    #[test]
    fn sweep_seed_folders_pool_into_one_row_per_variant() {
        let sweep = Path::new("out/sweeps/c4");
        let rl = vec![
            (
                sweep.join("apes/seed_0/summary.json"),
                transfer("apes", &[0.0]),
            ),
            (
                sweep.join("h1/seed_0/summary.json"),
                transfer("h1", &[2.0, 2.0]),
            ),
            (
                sweep.join("apes/seed_1/summary.json"),
                transfer("apes", &[4.0]),
            ),
            (
                sweep.join("apes/seed_2/summary.json"),
                transfer("apes", &[8.0]),
            ),
            // an ablation cell of the same variant, and two single runs: rows of their own
            (
                Path::new("out/abl/u4/seed_0/summary.json").into(),
                transfer("apes", &[1.0]),
            ),
            (
                Path::new("out/t/a/summary.json").into(),
                transfer("apes", &[3.0]),
            ),
            (
                Path::new("out/t/b/summary.json").into(),
                transfer("apes", &[5.0]),
            ),
        ];
        let g = seed_groups(&rl);
        assert_eq!(g.len(), 5);
        assert_eq!(g.iter().map(|g| g.n_seeds).sum::<usize>(), 8);
        assert_eq!(g[0].summary.variant, "apes");
        assert_eq!(g[0].n_seeds, 3);
        assert!((g[0].mean - 4.0).abs() < 1e-12);
        assert!((g[0].std - (32.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(g[0].run, sweep.join("apes"));
        assert_eq!(g[1].n_seeds, 2);
        assert!((g[1].mean - 2.0).abs() < 1e-12 && g[1].std.abs() < 1e-12);
        assert_eq!(g[1].run, sweep.join("h1/seed_0/summary.json"));
    }

    /// Each env's runs sit beside that env's column of the thesis' tables (CubeStack's Nc = 4
    /// has a maximum of 4 like no CorridorMaze task, and no KL-a or flat row).
    #[test]
    fn thesis_numbers_are_the_runs_own_envs() {
        assert_eq!(thesis_4_3("CorridorMaze", "h1"), Some([0.05, 0.22]));
        assert_eq!(thesis_4_3("CubeStack", "h1"), Some([0.05, 0.65]));
        assert_eq!(thesis_4_3("CubeStack", "h1_kl_a"), None);
        assert_eq!(thesis_4_2("CorridorMaze", 1.0, "apes"), Some(0.90));
        assert_eq!(thesis_4_2("CorridorMaze", 8.0, "apes"), Some(6.70));
        assert_eq!(thesis_4_2("CubeStack", 4.0, "apes"), Some(3.30));
        assert_eq!(thesis_4_2("CubeStack", 4.0, "h1_flat"), None);
        assert_eq!(thesis_4_2("Cartpole", 1.0, "apes"), None);
    }
}
