//! Model properties: shapes, masking, AoI decay, the alpha_min constraint, save-load round
//! trip, context steps, and a tiny training run whose validation loss falls.

use aoifusion_eval::pipeline::{prepare, PipelineConfig};
use aoifusion_nn::data::{make_batch, make_batch_with, Normalization, Part};
use aoifusion_nn::inference::predict;
use aoifusion_nn::model::ModelConfig;
use aoifusion_nn::training::{load, save, train, TrainConfig, TrainingData, WindowNet};
use burn::prelude::*;
use burn::tensor::{Distribution, TensorData};

fn small(anchors: usize) -> ModelConfig {
    ModelConfig {
        hidden: 16,
        ..ModelConfig::new(anchors, [0.5, 0.5, 0.5], 0.5)
    }
}

fn inputs(b: usize, t: usize, a: usize, device: &Device) -> [Tensor<3>; 6] {
    let imu = Tensor::random([b, t, 3], Distribution::Normal(0.0, 1.0), device);
    let range = Tensor::random([b, t, a], Distribution::Normal(0.0, 1.0), device);
    let rate = Tensor::random([b, t, a], Distribution::Normal(0.0, 1.0), device);
    let aoi = Tensor::random([b, t, a], Distribution::Uniform(0.0, 20.0), device);
    let mask = Tensor::random([b, t, a], Distribution::Bernoulli(0.5), device);
    let avail = Tensor::ones([b, t, a], device);
    [imu, range, rate, aoi, mask, avail]
}

fn to_vec(t: Tensor<3>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn output_shapes_and_step_bound() {
    let device = aoifusion_nn::device::compute_device();
    let model = small(6).init(&device);
    let [imu, range, rate, aoi, mask, avail] = inputs(2, 7, 6, &device);
    let out = model.forward(imu, range, rate, aoi, mask, avail);
    assert_eq!(out.dp.dims(), [2, 7, 3]);
    assert_eq!(out.alpha.dims(), [2, 7, 1]);
    // |dp| <= s by the s tanh(f / s) head; alpha in [0, 1]
    assert!(to_vec(out.dp).iter().all(|v| v.abs() <= 0.5 + 1e-6));
    assert!(to_vec(out.alpha).iter().all(|v| (0.0..=1.0).contains(v)));
}

#[test]
fn a_fully_masked_anchor_changes_nothing() {
    let device = aoifusion_nn::device::compute_device();
    let model = small(4).init(&device);
    let [imu, range, rate, aoi, _, _] = inputs(1, 9, 4, &device);
    // anchor 2 never observed: mask and availability 0
    let mut m = vec![1.0f32; 9 * 4];
    let mut av = vec![1.0f32; 9 * 4];
    for k in 0..9 {
        m[k * 4 + 2] = 0.0;
        av[k * 4 + 2] = 0.0;
    }
    let mask = Tensor::<3>::from_data(TensorData::new(m, [1, 9, 4]), &device);
    let avail = Tensor::<3>::from_data(TensorData::new(av, [1, 9, 4]), &device);
    let a = model.forward(
        imu.clone(),
        range.clone(),
        rate.clone(),
        aoi.clone(),
        mask.clone(),
        avail.clone(),
    );
    // change anchor 2's range and age arbitrarily
    let noise = Tensor::<3>::random([1, 9, 4], Distribution::Normal(0.0, 5.0), &device);
    let sel: Vec<f32> = (0..36)
        .map(|i| if i % 4 == 2 { 1.0 } else { 0.0 })
        .collect();
    let sel = Tensor::<3>::from_data(TensorData::new(sel, [1, 9, 4]), &device);
    let b = model.forward(
        imu,
        range + noise.clone() * sel.clone(),
        rate + noise.clone() * sel.clone(),
        aoi + noise.abs() * sel,
        mask,
        avail,
    );
    for (x, y) in to_vec(a.dp).iter().zip(to_vec(b.dp)) {
        assert!((x - y).abs() < 1e-5, "{x} vs {y}");
    }
}

#[test]
fn aoi_decay_falls_with_age_and_alpha_min_holds_without_ranges() {
    let device = aoifusion_nn::device::compute_device();
    let cfg = small(3);
    let model = cfg.init(&device);
    let lambda: Vec<f32> = model.lambda().into_data().try_to_vec::<f32>().unwrap();
    assert!(lambda.iter().all(|&l| l > 0.0));
    let decay = |tau: f32| (-tau / lambda[0]).exp();
    assert!(decay(0.0) > decay(1.0) && decay(1.0) > decay(10.0));
    let [imu, range, rate, aoi, _, avail] = inputs(2, 5, 3, &device);
    let mask = Tensor::zeros([2, 5, 3], &device);
    let out = model.forward(imu, range, rate, aoi, mask, avail);
    assert!(to_vec(out.alpha)
        .iter()
        .all(|&a| a as f64 >= cfg.alpha_min - 1e-6));
}

#[test]
fn tiny_training_lowers_validation_loss_and_a_saved_model_predicts_the_same() {
    let scenario = aoifusion_sim::Scenario::builtin("nordkette").unwrap();
    let rec = aoifusion_sim::simulate(&scenario, 3).unwrap();
    let prep = prepare(&rec, &PipelineConfig::default()).unwrap();
    let reference = aoifusion_preprocess::GridReference::from_recording(&rec, &prep.grid);
    let cfg = TrainConfig {
        window: 40,
        stride: 40,
        batch: 16,
        max_epochs: 6,
        patience: Some(10),
        warmup_epochs: 1,
        lr: 3e-3,
        ..Default::default()
    };
    let trained = train(
        &TrainingData::single(
            &prep.grid,
            &reference,
            &prep.uwb.estimate.pos_m,
            &prep.split,
        ),
        small(rec.anchors.len()),
        &cfg,
        false,
    )
    .unwrap();
    let first = trained.log.first().unwrap().val_loss;
    let best = trained
        .log
        .iter()
        .map(|l| l.val_loss)
        .fold(f64::INFINITY, f64::min);
    assert!(best < first, "validation loss {first} -> best {best}");
    let dir = tempfile::tempdir().unwrap();
    save(&trained, dir.path()).unwrap();
    for f in [
        "model.bpk",
        "config.json",
        "normalization.json",
        "training_log.csv",
    ] {
        assert!(dir.path().join(f).is_file(), "{f}");
    }
    let (loaded, norm, _) = load::<ModelConfig>(dir.path()).unwrap();
    let fixes = &prep.uwb.estimate.pos_m;
    let test = prep.split.test.clone();
    let a = predict(
        &trained.model,
        &trained.normalization,
        &prep.grid,
        fixes,
        aoifusion_core::Vec3::zeros(),
        test.clone(),
        40,
        "m",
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
        "m",
    )
    .unwrap();
    assert_eq!(a.estimate.pos_m, b.estimate.pos_m);
    // a grid with other anchors is refused
    let mut other = prep.grid.clone();
    other.anchor_ids[0] = 99;
    assert!(predict(
        &loaded,
        &norm,
        &other,
        fixes,
        aoifusion_core::Vec3::zeros(),
        0..10,
        40,
        "m"
    )
    .is_err());
    // a folder of another method is refused with a clear error
    let e = load::<aoifusion_nn::bilstm::BiLstmConfig>(dir.path())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("holds a `aoi-fusionnet` model"), "{e}");
}

#[test]
fn anchor_pooling_after_the_hidden_layer_equals_pooling_the_encodings() {
    // sum_a w_a MLP(x_a) / (sum_a w_a + eps), computed the direct way
    let device = aoifusion_nn::device::compute_device();
    let mlp = aoifusion_nn::model::Mlp::new(5, 8, 4, &device);
    let x = Tensor::<4>::random([2, 3, 6, 5], Distribution::Normal(0.0, 1.0), &device);
    let w = Tensor::<3>::random([2, 3, 6], Distribution::Uniform(0.0, 1.0), &device);
    let direct = (mlp.forward(x.clone()) * w.clone().unsqueeze_dim::<4>(3))
        .sum_dim(2)
        .reshape([2, 3, 4])
        / (w.clone().sum_dim(2) + 1e-6);
    let pooled = mlp.weighted_mean(x, w);
    let diff = (direct - pooled).abs().max().into_scalar::<f32>();
    assert!(diff < 1e-5, "{diff}");
}

#[test]
fn context_steps_are_the_inputs_before_a_window_and_carry_no_targets() {
    let device = aoifusion_nn::device::compute_device();
    let scenario = aoifusion_sim::Scenario::builtin("nordkette").unwrap();
    let rec = aoifusion_sim::simulate(&scenario, 3).unwrap();
    let prep = prepare(&rec, &PipelineConfig::default()).unwrap();
    let reference = aoifusion_preprocess::GridReference::from_recording(&rec, &prep.grid);
    let part = Part {
        grid: &prep.grid,
        reference: &reference,
        uwb_fix_m: &prep.uwb.estimate.pos_m,
        steps: 0..prep.grid.len(),
    };
    let plain = Normalization::fit(std::slice::from_ref(&part), 20).unwrap();
    let norm = Normalization {
        context_steps: 10,
        ..plain.clone()
    };
    let (t0, t) = (300, 30);
    let with = make_batch(&[(&part, t0)], &norm, t, &device);
    let earlier = make_batch(&[(&part, t0 - 10)], &plain, t + 10, &device);
    let alone = make_batch(&[(&part, t0)], &plain, t, &device);
    assert_eq!((with.context, alone.context), (10, 0));
    // the inputs are those of the T + C steps from t0 + 1 - C, the targets the window's
    for (a, b) in [
        (&with.imu, &earlier.imu),
        (&with.range, &earlier.range),
        (&with.rate, &earlier.rate),
        (&with.aoi, &earlier.aoi),
        (&with.mask, &earlier.mask),
        (&with.avail, &earlier.avail),
    ] {
        assert_eq!(to_vec(a.clone()), to_vec(b.clone()));
    }
    assert_eq!(to_vec(with.target.clone()), to_vec(alone.target.clone()));
    // a window too close to the grid's start gets the context there is, and so does its batch
    let near = make_batch(&[(&part, t0), (&part, 4)], &norm, t, &device);
    assert_eq!(near.context, 5);
    // fewer context steps (a training batch draws its number): the last ones of the window's
    let fewer = make_batch_with(&[(&part, t0)], &norm, t, 3, &device, &[]);
    assert_eq!(fewer.context, 3);
    assert_eq!(
        to_vec(fewer.imu.clone()),
        to_vec(with.imu.clone().narrow(1, 7, t + 3))
    );
    // the network predicts the window's steps only, as it does for them without cutting off
    // its outputs for the context steps, and the context changes them
    let model = small(rec.anchors.len()).init(&device);
    let (window, alpha) = model.increments(&with);
    assert_eq!(window.dims(), [1, t, 3]);
    assert_eq!(alpha.unwrap().dims(), [1, t, 1]);
    let all = model.forward(
        with.imu.clone(),
        with.range.clone(),
        with.rate.clone(),
        with.aoi.clone(),
        with.mask.clone(),
        with.avail.clone(),
    );
    let diff = (window.clone() - all.dp.narrow(1, 10, t))
        .abs()
        .max()
        .into_scalar::<f32>();
    assert!(diff < 1e-6, "{diff}");
    let (from_zero, _) = model.increments(&alone);
    assert_ne!(to_vec(window), to_vec(from_zero));
    // a prediction from the grid's start (first window short of context) places every
    // window's increments where a prediction of the later windows alone does
    let fixes = &prep.uwb.estimate.pos_m;
    let whole = predict(
        &model,
        &norm,
        &prep.grid,
        fixes,
        aoifusion_core::Vec3::zeros(),
        0..120,
        40,
        "m",
    )
    .unwrap();
    let later = predict(
        &model,
        &norm,
        &prep.grid,
        fixes,
        aoifusion_core::Vec3::zeros(),
        40..120,
        40,
        "m",
    )
    .unwrap();
    let inc = |p: &[Option<aoifusion_core::Vec3>], k: usize| p[k + 1].unwrap() - p[k].unwrap();
    for k in 40..119 {
        let d = inc(&whole.estimate.pos_m, k) - inc(&later.estimate.pos_m, k);
        assert!(d.norm() < 1e-9, "step {k}: {d}");
        assert_eq!(whole.alpha[k + 1], later.alpha[k + 1]);
    }
    assert!(whole.estimate.pos_m[1..120].iter().all(Option::is_some));
}

#[test]
fn a_batch_computed_in_two_halves_gives_every_window_the_same_outputs() {
    use aoifusion_nn::bench::{synthetic_batch, BenchShape};
    use aoifusion_nn::training::outputs_in_halves;
    let device = aoifusion_nn::device::compute_device();
    // the product's sizes (hidden 128, 200 steps after 40 of context), with the variance head
    let cfg = ModelConfig {
        hidden: 128,
        displacement_variance: true,
        ..small(4)
    };
    let model = cfg.init(&device);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    // one chunk of recurrence rows (whole), two, two and a window (whole: a half of one
    // window would round differently), three, and more
    for batch in [3, 34, 64, 65, 97] {
        let shape = BenchShape {
            batch,
            window: 200,
            anchors: 4,
            hidden: 128,
            context: 40,
        };
        let b = synthetic_batch(&shape, &device);
        let whole = model.outputs(&b);
        let halves = pool.install(|| outputs_in_halves(&model, &b));
        assert_eq!(to_vec(whole.dp), to_vec(halves.dp), "batch {batch}");
        assert_eq!(
            to_vec(whole.alpha.unwrap()),
            to_vec(halves.alpha.unwrap()),
            "batch {batch}"
        );
        assert_eq!(
            to_vec(whole.var.unwrap()),
            to_vec(halves.var.unwrap()),
            "batch {batch}"
        );
    }
}

/// Every float parameter's gradient in `grads`, flattened in the model's visiting order.
fn gradients_of<M: burn::module::Module>(
    model: &M,
    grads: &burn::optim::GradientsParams,
) -> Vec<Vec<f32>> {
    struct Visit<'a>(&'a burn::optim::GradientsParams, Vec<Vec<f32>>);
    impl burn::module::ModuleVisitor for Visit<'_> {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            let g = self
                .0
                .get::<D>(param.id)
                .expect("every parameter has a gradient");
            self.1.push(g.into_data().try_to_vec::<f32>().unwrap());
        }
    }
    let mut v = Visit(grads, Vec::new());
    model.visit(&mut v);
    v.1
}

#[test]
fn a_batch_trained_in_two_halves_gets_the_whole_batchs_loss_and_gradients() {
    use aoifusion_nn::bench::{synthetic_batch, BenchShape};
    use aoifusion_nn::training::loss_and_gradients;
    let device = aoifusion_nn::device::compute_device().autodiff();
    let model = ModelConfig {
        displacement_variance: true,
        ..small(4)
    }
    .init(&device);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let halves_cfg = TrainConfig::default();
    assert!(halves_cfg.parallel_halves, "the default trains in halves");
    let whole_cfg = TrainConfig {
        parallel_halves: false,
        ..halves_cfg
    };
    // two equal halves, and halves of 64 and 6 windows (split at a chunk of 32 rows)
    for batch in [64, 70] {
        let shape = BenchShape {
            batch,
            window: 50,
            anchors: 4,
            hidden: 16,
            context: 10,
        };
        let b = synthetic_batch(&shape, &device);
        let (lw, gw) = pool.install(|| loss_and_gradients(&model, &b, &whole_cfg));
        let (lh, gh) = pool.install(|| loss_and_gradients(&model, &b, &halves_cfg));
        assert!(
            (lw - lh).abs() <= 1e-5 * lw.abs(),
            "batch {batch}: {lw} {lh}"
        );
        let largest = |g: &[f32]| g.iter().fold(1e-6f32, |m, x| m.max(x.abs()));
        let (gw, gh) = (gradients_of(&model, &gw), gradients_of(&model, &gh));
        assert_eq!(gw.len(), gh.len());
        // the halves did run: their sums round differently from the whole batch's
        assert_ne!(gw, gh, "batch {batch}");
        for (w, h) in gw.iter().zip(&gh) {
            let scale = largest(w);
            for (x, y) in w.iter().zip(h) {
                assert!(
                    (x - y).abs() <= 1e-4 * scale,
                    "batch {batch}: {x} against {y}"
                );
            }
        }
        // the halves' gradients are not the whole batch's to the bit, but close: and a
        // gradient of one half alone is not close, so the test sees a missing half
        let (_, ga) = pool.install(|| loss_and_gradients(&model, &b.split_at(32).0, &whole_cfg));
        let ga = gradients_of(&model, &ga);
        let differs = gw.iter().zip(&ga).any(|(w, a)| {
            let scale = largest(w);
            w.iter().zip(a).any(|(x, y)| (x - y).abs() > 1e-2 * scale)
        });
        assert!(differs, "batch {batch}");
    }
}

#[test]
fn a_training_stops_after_its_patience_and_never_without_one() {
    use aoifusion_nn::training::patience_exhausted;
    assert_eq!(
        TrainConfig::default().patience,
        None,
        "the schedule runs to its end"
    );
    assert!(!patience_exhausted(180, 3, None));
    // the best at epoch 3: 19 epochs without a better one go on, the 20th stops
    assert!(!patience_exhausted(22, 3, Some(20)));
    assert!(patience_exhausted(23, 3, Some(20)));
    // no best recorded
    assert!(!patience_exhausted(19, 0, Some(20)));
    assert!(patience_exhausted(20, 0, Some(20)));
}
