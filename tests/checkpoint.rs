//! A burn module and its Adam state survive a checkpoint round trip exactly.
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use embodied::run::{latest_checkpoint, save_checkpoint};
use embodied::tensors::{matrix, to_vec};
use models::MlpConfig;

fn step(
    model: models::Mlp,
    optim: &mut burn::optim::ModuleOptimizer,
    device: &Device,
) -> models::Mlp {
    let x = matrix(
        (0..40).map(|i| (i as f32 * 0.37).sin()).collect(),
        8,
        5,
        device,
    );
    let loss = model.forward(x).square().mean();
    let grads = GradientsParams::from_grads(loss.backward(), &model);
    optim.step(1e-2, model, grads)
}

#[test]
fn module_and_optimizer_round_trip_restores_identical_outputs() {
    for backend in [embodied::Backend::Flex, embodied::Backend::Ndarray] {
        let device = backend.autodiff();
        device.seed(1);
        let cfg = MlpConfig::new(5, 3).with_hidden(vec![32, 32]);
        let mut model = cfg.init(&device);
        let mut optim = AdamConfig::new().init();
        model = step(model, &mut optim, &device);

        let dir = tempfile::tempdir().unwrap();
        save_checkpoint(dir.path(), 1, 0, |d| {
            model
                .clone()
                .save_file(d.join("m.bpk"))
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            optim
                .save(d.join("o.bpk"))
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            Ok(())
        })
        .unwrap();

        // a differently initialised model loads the same weights
        device.seed(99);
        let ck = latest_checkpoint(dir.path()).unwrap().unwrap();
        let mut restored = cfg.init(&device).load_file(ck.join("m.bpk"));
        let mut restored_optim = AdamConfig::new().init().load(ck.join("o.bpk")).unwrap();
        let x = matrix((0..20).map(|i| i as f32 / 7.0).collect(), 4, 5, &device);
        assert_eq!(
            to_vec(model.forward(x.clone())),
            to_vec(restored.forward(x.clone())),
            "{backend:?}: forward differs"
        );

        // and the optimiser continues identically (Adam moments and step count restored)
        model = step(model, &mut optim, &device);
        restored = step(restored, &mut restored_optim, &device);
        assert_eq!(
            to_vec(model.forward(x.clone())),
            to_vec(restored.forward(x)),
            "{backend:?}: next step differs"
        );
    }
}
