//! LC-Bi-LSTM: bidirectionality, the WMSE weighting, save-load round trip.

use aoifusion_eval::pipeline::{prepare, PipelineConfig};
use aoifusion_nn::bilstm::{BiLstmConfig, BiLstmPreset, LcBiLstm};
use aoifusion_nn::inference::predict;
use aoifusion_nn::training::{load, save, train, wmse_loss, NetConfig, TrainConfig, TrainingData};
use burn::prelude::*;
use burn::tensor::Distribution;

fn tiny() -> BiLstmConfig {
    BiLstmConfig {
        hidden: 8,
        layers: 2,
        ..BiLstmConfig::new(BiLstmPreset::Default)
    }
}

fn outputs(net: &LcBiLstm, acc: Tensor<3>, pos: Tensor<3>) -> Vec<f32> {
    net.forward(acc, pos)
        .into_data()
        .try_to_vec::<f32>()
        .unwrap()
}

#[test]
fn an_output_depends_on_past_and_future_inputs() {
    let device = aoifusion_nn::device::compute_device();
    device.seed(1);
    let net = tiny().build(&device);
    let (t, k) = (12, 5);
    let acc = Tensor::<3>::random([1, t, 3], Distribution::Normal(0.0, 1.0), &device);
    let pos = Tensor::<3>::random([1, t, 3], Distribution::Normal(0.0, 1.0), &device);
    let base = outputs(&net, acc.clone(), pos.clone());
    // change one input step at a time and see which output steps move
    let moved = |step: usize| {
        let bump = Tensor::<3>::zeros([1, t, 3], &device).slice_assign(
            [0..1, step..step + 1, 0..3],
            Tensor::ones([1, 1, 3], &device),
        );
        let out = outputs(&net, acc.clone() + bump, pos.clone());
        (out[k * 3] - base[k * 3]).abs() > 1e-6
    };
    assert!(
        moved(k - 3),
        "a past input must reach step {k} (forward direction)"
    );
    assert!(
        moved(k + 3),
        "a future input must reach step {k} (backward direction)"
    );
    assert!(
        moved(t - 1),
        "the last input must reach step {k} through the reversed pass"
    );
}

#[test]
fn wmse_weights_each_axis() {
    let device = aoifusion_nn::device::compute_device();
    let zero = Tensor::<3>::zeros([1, 2, 3], &device);
    let e = Tensor::<1>::from_floats([1.0, 2.0, 3.0, 1.0, 2.0, 3.0], &device).reshape([1, 2, 3]);
    // per step 1 * 1 + 1 * 4 + 2 * 9 = 23
    let l = wmse_loss(e.clone(), zero.clone(), [1.0, 1.0, 2.0]).into_scalar::<f32>();
    assert!((l - 23.0).abs() < 1e-5, "{l}");
    let l = wmse_loss(e, zero, [0.0, 0.0, 1.0]).into_scalar::<f32>();
    assert!((l - 9.0).abs() < 1e-5, "{l}");
}

#[test]
fn a_saved_bilstm_predicts_the_same() {
    let scenario = aoifusion_sim::Scenario::builtin("nordkette").unwrap();
    let rec = aoifusion_sim::simulate(&scenario, 4).unwrap();
    let prep = prepare(&rec, &PipelineConfig::default()).unwrap();
    let reference = aoifusion_preprocess::GridReference::from_recording(&rec, &prep.grid);
    let fixes = &prep.uwb.estimate.pos_m;
    let cfg = TrainConfig {
        window: 40,
        stride: 40,
        batch: 16,
        max_epochs: 2,
        ..BiLstmConfig::train_config(0)
    };
    let data = TrainingData::single(&prep.grid, &reference, fixes, &prep.split);
    let trained = train(&data, tiny(), &cfg, false).unwrap();
    let dir = tempfile::tempdir().unwrap();
    save(&trained, dir.path()).unwrap();
    let (loaded, norm, mcfg) = load::<BiLstmConfig>(dir.path()).unwrap();
    assert_eq!(mcfg, tiny());
    let test = prep.split.test.clone();
    let a = predict(
        &trained.model,
        &norm,
        &prep.grid,
        fixes,
        aoifusion_core::Vec3::zeros(),
        test.clone(),
        40,
        "b",
    )
    .unwrap();
    let b = predict(
        &loaded,
        &norm,
        &prep.grid,
        fixes,
        aoifusion_core::Vec3::zeros(),
        test,
        40,
        "b",
    )
    .unwrap();
    assert_eq!(a.estimate.pos_m, b.estimate.pos_m);
    assert!(
        a.alpha.iter().all(Option::is_none),
        "LC-Bi-LSTM has no gate"
    );
}
