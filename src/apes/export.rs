//! Exported priors: the design promise "export learned priors as checkpoints". BC writes each
//! prior to a folder of its own, `manifest.toml` (what it is and what it reads) beside the
//! modules (`prior.bpk`: πH0 with its mask logits, KL-a's πL0 or the flat πL0; `low.bpk`: the
//! πL it shares with π; `high.bpk`: π's πH, for transfer's optional warm start). Transfer loads
//! a prior by path and refuses one whose layout does not fit its env, naming the mismatch.
use std::path::Path;

use anyhow::{Context, Result};
use burn::module::Module;
use burn::prelude::*;
use models::{ActionBox, LatentGaussian, Mlp};
use serde::{Deserialize, Serialize};

use super::model::{HierPolicy, ModelConfig, Prior, PriorKind};
use crate::config::ConfigError;
use crate::run::{load_parts, save_parts, write_atomic, Part};

/// Version of the folder layout below.
pub const FORMAT: u32 = 1;

/// What an exported prior is and what it reads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// [`FORMAT`].
    pub format: u32,
    /// The prior's name (`apes`, `h1`, `h1_kl_a`, ...).
    pub name: String,
    /// The env it was distilled in.
    pub env: String,
    /// Entries of that env's observation.
    pub obs_dim: usize,
    /// Its action box.
    pub action_box: ActionBox,
    /// Sizes and every module's input selection (the observation layout it reads).
    pub model: ModelConfig,
    /// The mask the prior reads its history through (frozen: `1(w > 0)` for APES).
    pub mask: Vec<f32>,
    /// `ρ(m)`.
    pub rho_m: f64,
    /// The per-step KL from π at the end of BC.
    pub kl: f64,
    /// The BC run folder and seed it came from.
    pub source: String,
    /// The BC seed.
    pub seed: u64,
}

/// Writes `prior` (with π's modules) to `dir` atomically: a temporary folder renamed into
/// place.
pub fn export(dir: &Path, manifest: &Manifest, prior: &Prior, pi: &HierPolicy) -> Result<()> {
    let tmp = dir.with_extension("tmp");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp)?;
    }
    std::fs::create_dir_all(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
    let (mut prior, mut low, mut high) = (prior.valid(), pi.low.valid(), pi.high.valid());
    save_parts(
        vec![
            Part::module("prior", &mut prior),
            Part::module("low", &mut low),
            Part::module("high", &mut high),
        ],
        &tmp,
    )?;
    let text = toml::to_string(manifest).context("manifest as TOML")?;
    write_atomic(&tmp.join("manifest.toml"), text.as_bytes())?;
    if dir.exists() {
        std::fs::remove_dir_all(dir)?;
    }
    std::fs::rename(&tmp, dir)
        .with_context(|| format!("cannot move {} into place", dir.display()))?;
    Ok(())
}

/// A prior read back: its manifest, the prior, the πL it shares and π's πH, on `device`.
pub struct Imported {
    /// The manifest.
    pub manifest: Manifest,
    /// The prior (mask set from the manifest).
    pub prior: Prior,
    /// π's πL.
    pub low: LatentGaussian,
    /// π's πH.
    pub high: Mlp,
}

/// The manifest of the prior in `dir`, unchecked.
pub fn read_manifest(dir: &Path) -> Result<Manifest> {
    let path = dir.join("manifest.toml");
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "prior {}: cannot read manifest.toml (expected a folder written by `apes bc`, e.g. runs/out/apes_bc/<run>/priors/apes)",
            dir.display()
        )
    })?;
    toml::from_str(&text).with_context(|| format!("{}: not an APES prior manifest", path.display()))
}

/// Reads the prior in `dir` for an env `env_id` with `obs_dim` observation entries and action
/// box `bx`; every mismatch is an error naming the manifest, the field and both values.
pub fn import(
    dir: &Path,
    env_id: &str,
    obs_dim: usize,
    bx: &ActionBox,
    device: &Device,
) -> Result<Imported> {
    let path = dir.join("manifest.toml");
    let m = read_manifest(dir)?;
    let bad = |key: &str, message: String| -> anyhow::Error {
        ConfigError::Field {
            path: path.clone(),
            key: key.into(),
            message,
        }
        .into()
    };
    if m.format != FORMAT {
        return Err(bad(
            "format",
            format!("{} (this build reads {FORMAT})", m.format),
        ));
    }
    if m.env != env_id {
        return Err(bad(
            "env",
            format!(
                "`{}`: the prior was distilled in {}, this run's env is {env_id}",
                m.env, m.env
            ),
        ));
    }
    if m.obs_dim != obs_dim {
        return Err(bad(
            "obs_dim",
            format!(
                "{}: the prior reads observations of {} entries, env {env_id} has {obs_dim}",
                m.obs_dim, m.obs_dim
            ),
        ));
    }
    if &m.action_box != bx {
        return Err(bad(
            "action_box",
            format!(
                "{:?}..{:?}: env {env_id}'s box is {:?}..{:?}",
                m.action_box.low, m.action_box.high, bx.low, bx.high
            ),
        ));
    }
    for (key, spec) in [
        ("low", &m.model.inputs.low),
        ("prior", &m.model.inputs.prior),
    ] {
        if let Some(why) = spec.problem(obs_dim) {
            return Err(bad(&format!("model.inputs.{key}"), why));
        }
    }
    let kind = PriorKind::parse(&m.name).map_err(|e| bad("name", e))?;
    let act = bx.dim();
    let width = m.model.inputs.prior.width(act);
    if m.mask.len() != width {
        return Err(bad(
            "mask",
            format!("{} entries, model.inputs.prior reads {width}", m.mask.len()),
        ));
    }
    let mut prior = Prior::new(kind, &m.model, act, device);
    let mut pi = HierPolicy::new(&m.model, act, device);
    load_parts(
        vec![
            Part::module("prior", &mut prior),
            Part::module("low", &mut pi.low),
            Part::module("high", &mut pi.high),
        ],
        dir,
    )
    .with_context(|| format!("prior {}: modules do not match its manifest", dir.display()))?;
    prior.mask = m.mask.clone();
    Ok(Imported {
        manifest: m,
        prior,
        low: pi.low,
        high: pi.high,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::apes::inputs::InputSpec;
    use crate::apes::model::Inputs;
    use crate::test_util::says;
    use rand::SeedableRng;

    pub(crate) fn tiny_model() -> ModelConfig {
        let spec = |current: Vec<[usize; 2]>, slots, slot_action| InputSpec {
            current,
            slots,
            slot_obs: vec![[0, 4]],
            slot_action,
        };
        ModelConfig {
            latents: 3,
            hidden: vec![16],
            log_std_min: -5.0,
            log_std_max: 2.0,
            mask_temperature: 0.5,
            mask_init_logit: 3.0,
            latent_input_scale: 1.0,
            inputs: Inputs {
                high: spec(vec![[4, 8]], 3, true),
                low: spec(vec![], 1, false),
                prior: spec(vec![], 4, true),
            },
        }
    }

    /// A prior exported and imported acts exactly like the original (π's actions and πH0's
    /// latent distribution, bit for bit), and a prior that does not fit is refused with
    /// the manifest, the field and both values named.
    #[test]
    fn exported_prior_round_trips_and_a_mismatch_is_refused() {
        let d = Device::flex();
        d.seed(5);
        let m = tiny_model();
        let bx = ActionBox::new(vec![0.0], vec![1.0]);
        let mut prior = Prior::new(PriorKind::Learned, &m, 1, &d);
        prior.freeze_mask();
        let pi = HierPolicy::new(&m, 1, &d);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("apes");
        let manifest = Manifest {
            format: FORMAT,
            name: "apes".into(),
            env: "CorridorMaze".into(),
            obs_dim: 8,
            action_box: bx.clone(),
            model: m.clone(),
            mask: prior.mask.clone(),
            rho_m: models::density(&prior.mask),
            kl: 0.5,
            source: "test".into(),
            seed: 0,
        };
        export(&path, &manifest, &prior, &pi).unwrap();
        let back = import(&path, "CorridorMaze", 8, &bx, &d).unwrap();
        assert_eq!(back.manifest, manifest);
        let x = Tensor::<2>::random([5, 19], burn::tensor::Distribution::Normal(0.0, 1.0), &d);
        let s = Tensor::<2>::random([5, 4], burn::tensor::Distribution::Normal(0.0, 1.0), &d);
        let xp = Tensor::<2>::random([5, 20], burn::tensor::Distribution::Normal(0.0, 1.0), &d);
        let again = HierPolicy {
            high: back.high,
            low: back.low,
        };
        for i in 0..5 {
            let row = |t: &Tensor<2>| t.clone().slice([i..i + 1, 0..t.dims()[1]]);
            let mut r1 = rand::rngs::StdRng::seed_from_u64(i as u64);
            let mut r2 = rand::rngs::StdRng::seed_from_u64(i as u64);
            let a = pi.act(row(&x), row(&s), &bx, &mut r1, false);
            let b = again.act(row(&x), row(&s), &bx, &mut r2, false);
            assert_eq!(a, b, "π acts differently after the round trip");
        }
        let q = |p: &Prior| {
            let (g, _) = p.gate(xp.clone(), None);
            crate::tensors::to_vec(p.high_dist(g).unwrap().log_probs)
        };
        assert_eq!(
            q(&prior),
            q(&back.prior),
            "πH0 differs after the round trip"
        );

        let err = |e: anyhow::Error| format!("{e:#}");
        let e = err(import(&path, "CorridorMaze", 10, &bx, &d).err().unwrap());
        says(&e, &["manifest.toml", "obs_dim", "8 entries", "has 10"]);
        let e = err(import(&path, "CubeStack", 8, &bx, &d).err().unwrap());
        says(&e, &["env", "CorridorMaze", "CubeStack"]);
        let wide = ActionBox::new(vec![-1.0], vec![1.0]);
        let e = err(import(&path, "CorridorMaze", 8, &wide, &d).err().unwrap());
        says(&e, &["action_box"]);
        let e = err(import(dir.path(), "CorridorMaze", 8, &bx, &d)
            .err()
            .unwrap());
        says(&e, &["cannot read manifest.toml", "apes bc"]);
    }
}
