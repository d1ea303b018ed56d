//! Training on several recordings: the weighted epoch and normalization from the training
//! recordings only.

use aoifusion_eval::pipeline::{prepare, PipelineConfig, Prepared};
use aoifusion_nn::bilstm::{BiLstmConfig, BiLstmPreset};
use aoifusion_nn::data::{Normalization, Part};
use aoifusion_nn::training::{epoch_windows, train, TrainConfig, TrainingData};
use aoifusion_preprocess::GridReference;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// burn's backend seeds and draws initial weights from one process-wide generator, so the
/// trainings of this file's tests (run on parallel threads) take turns: otherwise one test's
/// initialization draws between another's seed and its model.
static TRAINING: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Holds [`TRAINING`] (a test that failed while holding it does not poison the others).
fn one_training_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    TRAINING.lock().unwrap_or_else(|e| e.into_inner())
}

fn starts() -> Vec<(usize, usize)> {
    (0..10)
        .map(|k| (0, k))
        .chain((0..8).map(|k| (1, 100 + k)))
        .collect()
}

fn count(order: &[(usize, usize)], w: (usize, usize)) -> usize {
    order.iter().filter(|&&x| x == w).count()
}

#[test]
fn unit_weights_shuffle_the_windows_as_an_unweighted_epoch() {
    use rand::seq::SliceRandom;
    let s = starts();
    let (mut a, mut pick) = (ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(9));
    let mut b = ChaCha8Rng::seed_from_u64(3);
    let order = epoch_windows(&s, &[1.0, 1.0], &mut a, &mut pick);
    let mut plain = s.clone();
    plain.shuffle(&mut b);
    assert_eq!(order, plain);
    let untouched = ChaCha8Rng::seed_from_u64(9);
    assert_eq!(pick.get_word_pos(), untouched.get_word_pos());
}

#[test]
fn weights_repeat_whole_windows_and_draw_a_new_share_each_epoch() {
    let s = starts();
    let (mut rng, mut pick) = (ChaCha8Rng::seed_from_u64(1), ChaCha8Rng::seed_from_u64(2));
    let first = epoch_windows(&s, &[2.0, 0.5], &mut rng, &mut pick);
    let second = epoch_windows(&s, &[2.0, 0.5], &mut rng, &mut pick);
    for order in [&first, &second] {
        assert_eq!(order.len(), 2 * 10 + 4);
        for k in 0..10 {
            assert_eq!(count(order, (0, k)), 2, "weight 2: every window twice");
        }
        let halves: Vec<_> = order.iter().filter(|w| w.0 == 1).collect();
        assert_eq!(halves.len(), 4, "weight 0.5: half of the 8 windows");
        assert!(
            halves.iter().all(|w| count(order, **w) == 1),
            "drawn without repeats"
        );
    }
    let share = |o: &[(usize, usize)]| {
        let mut v: Vec<_> = o.iter().filter(|w| w.0 == 1).copied().collect();
        v.sort();
        v
    };
    assert_ne!(
        share(&first),
        share(&second),
        "each epoch draws its own half"
    );
}

fn prepared(scenario: &str, seed: u64) -> (Prepared, GridReference) {
    prepared_from(&aoifusion_sim::Scenario::builtin(scenario).unwrap(), seed)
}

fn whole<'a>(p: &'a (Prepared, GridReference)) -> Part<'a> {
    Part {
        grid: &p.0.grid,
        reference: &p.1,
        uwb_fix_m: &p.0.uwb.estimate.pos_m,
        steps: 0..p.0.grid.len(),
    }
}

#[test]
fn normalization_comes_from_the_training_recordings_only() {
    let _serial = one_training_at_a_time();
    let a = prepared("drone-lab-dense", 1);
    let b = prepared("drone-lab-dense", 2);
    let mut v = prepared("drone-lab-dense", 3);
    // a validation recording far from the training ones: its fixes 50 m away
    for f in v.0.uwb.estimate.pos_m.iter_mut().flatten() {
        f.x += 50.0;
    }
    let cfg = TrainConfig {
        window: 40,
        stride: 40,
        batch: 16,
        max_epochs: 1,
        ..BiLstmConfig::train_config(0)
    };
    let net = BiLstmConfig {
        hidden: 8,
        layers: 1,
        ..BiLstmConfig::new(BiLstmPreset::Default)
    };
    let data = TrainingData {
        train: vec![whole(&a), whole(&b)],
        weights: vec![1.0, 2.0],
        val: whole(&v),
        extra_val: Vec::new(),
        augment: None,
    };
    let trained = train(&data, net, &cfg, false).unwrap();
    let expected = Normalization {
        context_steps: cfg.context_steps,
        ..Normalization::fit(&data.train, cfg.range_rate_baseline_steps).unwrap()
    };
    assert_eq!(trained.normalization, expected);
    let with_val = Normalization::fit(
        &[whole(&a), whole(&b), whole(&v)],
        cfg.range_rate_baseline_steps,
    )
    .unwrap();
    assert_ne!(trained.normalization.uwb_mean_m, with_val.uwb_mean_m);
    // one weight per training part
    let wrong = TrainingData {
        weights: vec![1.0],
        ..data
    };
    let e = train(&wrong, net, &cfg, false).err().expect("refused");
    assert!(
        e.to_string().contains("1 weights for 2 training parts"),
        "{e}"
    );
}

#[test]
fn a_training_resumed_from_its_checkpoint_ends_with_the_same_model() {
    let _serial = one_training_at_a_time();
    use aoifusion_nn::checkpoint::Checkpointing;
    use aoifusion_nn::training::train_with_checkpoints;
    use aoifusion_nn::NnError;
    let a = prepared("drone-lab-dense", 1);
    let v = prepared("drone-lab-dense", 2);
    let cfg = small_training(4);
    let net = small_net(&a.0);
    let data = TrainingData {
        train: vec![whole(&a)],
        weights: vec![1.5],
        val: whole(&v),
        extra_val: Vec::new(),
        augment: None,
    };
    let outputs = |m: &aoifusion_nn::model::AoiFusionNet, norm| {
        let steps = 0..v.0.grid.len();
        let fixes = &v.0.uwb.estimate.pos_m;
        aoifusion_nn::inference::predict(
            m,
            norm,
            &v.0.grid,
            fixes,
            Default::default(),
            steps,
            40,
            "x",
        )
        .unwrap()
        .estimate
        .pos_m
    };
    let whole_run = train(&data, net, &cfg, false).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut ck = Checkpointing {
        dir: dir.path().join("checkpoint"),
        resume: false,
        data_id: "test data".into(),
        stop_after_epochs: Some(2),
    };
    let e = train_with_checkpoints(&data, net, &cfg, false, Some(&ck)).err();
    assert!(matches!(e, Some(NnError::Stopped(_))), "{e:?}");
    ck.resume = true;
    ck.stop_after_epochs = None;
    // another data set is refused
    let other = Checkpointing {
        data_id: "other data".into(),
        ..ck.clone()
    };
    let e = train_with_checkpoints(&data, net, &cfg, false, Some(&other))
        .err()
        .unwrap();
    assert!(e.to_string().contains("written for other data"), "{e}");
    let resumed = train_with_checkpoints(&data, net, &cfg, false, Some(&ck)).unwrap();
    assert_eq!(resumed.best_epoch, whole_run.best_epoch);
    assert_eq!(resumed.log.len(), whole_run.log.len());
    for (x, y) in resumed.log.iter().zip(&whole_run.log) {
        assert_eq!(
            (x.train_loss, x.val_endpoint_m),
            (y.train_loss, y.val_endpoint_m)
        );
    }
    assert_eq!(
        outputs(&resumed.model, &resumed.normalization),
        outputs(&whole_run.model, &whole_run.normalization)
    );
}

/// The small AoI-FusionNet training of these tests: 40-step windows every 20 steps, batches
/// of 16, 10 context steps, `max_epochs` epochs.
fn small_training(max_epochs: usize) -> TrainConfig {
    TrainConfig {
        window: 40,
        stride: 20,
        batch: 16,
        max_epochs,
        context_steps: 10,
        ..TrainConfig::default()
    }
}

/// A 16-unit AoI-FusionNet for the anchors of `prep`.
fn small_net(prep: &Prepared) -> aoifusion_nn::model::ModelConfig {
    aoifusion_nn::model::ModelConfig {
        hidden: 16,
        ..aoifusion_nn::model::ModelConfig::new(prep.grid.anchor_ids.len(), [0.5, 0.5, 0.3], 0.6)
    }
}

fn prepared_from(s: &aoifusion_sim::Scenario, seed: u64) -> (Prepared, GridReference) {
    let rec = aoifusion_sim::simulate(s, seed).unwrap();
    let prep = prepare(&rec, &PipelineConfig::default()).unwrap();
    let reference = GridReference::from_recording(&rec, &prep.grid);
    (prep, reference)
}

#[test]
fn a_geometry_input_model_applies_to_a_layout_it_did_not_see() {
    let _serial = one_training_at_a_time();
    use aoifusion_nn::data::AnchorInput;
    use aoifusion_nn::model::ModelConfig;
    let base = aoifusion_sim::Scenario::builtin("drone-lab-dense").unwrap();
    let seen = prepared_from(&base, 1);
    // the unseen layout: one anchor fewer, the others moved by up to 1 m
    let mut moved = base.clone();
    moved.anchors.pop();
    for (i, a) in moved.anchors.iter_mut().enumerate() {
        a.pos_m[i % 3] += if i % 2 == 0 { 0.8 } else { -1.0 };
    }
    let unseen = prepared_from(&moved, 2);
    assert_ne!(seen.0.grid.anchor_ids, unseen.0.grid.anchor_ids);
    let cfg = small_training(2);
    let data = TrainingData {
        train: vec![whole(&seen)],
        weights: Vec::new(),
        val: whole(&seen),
        extra_val: Vec::new(),
        augment: None,
    };
    let model = |anchor_input| ModelConfig {
        anchor_input,
        ..small_net(&seen.0)
    };
    let predict = |t: &aoifusion_nn::training::Trained<ModelConfig>| {
        let g = &unseen.0;
        aoifusion_nn::inference::predict(
            &t.model,
            &t.normalization,
            &g.grid,
            &g.uwb.estimate.pos_m,
            Default::default(),
            0..g.grid.len(),
            40,
            "x",
        )
    };
    let geometry = train(&data, model(AnchorInput::Geometry), &cfg, false).unwrap();
    assert_eq!(geometry.normalization.anchor_input, AnchorInput::Geometry);
    assert!(geometry.normalization.residual_std_m > 0.0);
    let p = predict(&geometry).expect("a geometry model takes any layout");
    let pos: Vec<_> = p.estimate.pos_m.iter().flatten().collect();
    assert_eq!(pos.len(), unseen.0.grid.len());
    // bounded: each step's increment is at most the step scale per axis (s tanh(f / s))
    let s = geometry.normalization.step_scale_m;
    for w in pos.windows(2) {
        let d = w[1] - w[0];
        assert!(
            (0..3).all(|i| d[i].is_finite() && d[i].abs() <= s[i] + 1e-6),
            "{d:?}"
        );
    }
    // the paper's embedding ties the model to its layout: refused, with the reason
    let embedding = train(&data, model(AnchorInput::Embedding), &cfg, false).unwrap();
    let e = predict(&embedding).unwrap_err().to_string();
    assert!(
        e.contains("trained with anchors") && e.contains("geometry"),
        "{e}"
    );
    // same ids, moved: taken, and the moved anchors are named with their distance
    let mut shifted = base.clone();
    shifted.anchors[2].pos_m[0] += 2.0;
    let same_ids = prepared_from(&shifted, 3);
    let norm = &embedding.normalization;
    let moved = norm.moved_anchors(&same_ids.0.grid, 0.5);
    assert_eq!(moved.len(), 1);
    assert_eq!(moved[0].0, shifted.anchors[2].id);
    assert!((moved[0].1 - 2.0).abs() < 1e-9);
    assert!(norm.moved_anchors(&seen.0.grid, 0.5).is_empty());
    assert!(geometry
        .normalization
        .moved_anchors(&same_ids.0.grid, 0.5)
        .is_empty());
}

#[test]
fn a_geometry_input_model_trains_on_several_layouts_at_once_and_an_embedding_one_refuses() {
    let _serial = one_training_at_a_time();
    use aoifusion_nn::data::AnchorInput;
    use aoifusion_nn::model::ModelConfig;
    let base = aoifusion_sim::Scenario::builtin("drone-lab-dense").unwrap();
    let six = prepared_from(&base, 1);
    let mut fewer = base.clone();
    fewer.anchors.truncate(base.anchors.len() - 2);
    let other = prepared_from(&fewer, 2);
    let cfg = small_training(1);
    let data = TrainingData {
        train: vec![whole(&six), whole(&other)],
        weights: Vec::new(),
        val: whole(&other),
        extra_val: vec![whole(&six)],
        augment: None,
    };
    let model = |anchor_input| ModelConfig {
        anchor_input,
        ..small_net(&six.0)
    };
    let trained = train(&data, model(AnchorInput::Geometry), &cfg, false).unwrap();
    assert!(trained.log[0].train_loss.is_finite() && trained.log[0].val_loss.is_finite());
    // the gate prior pools every part's own anchors: the share of (step, anchor) pairs ranged
    let (mut ranged, mut pairs) = (0usize, 0usize);
    for g in [&six.0.grid, &other.0.grid] {
        for k in 0..g.len() {
            ranged += g.mask[k].iter().filter(|&&m| m).count();
            pairs += g.anchor_ids.len();
        }
    }
    let q = trained.normalization.q_prior;
    assert!((q - ranged as f64 / pairs as f64).abs() < 1e-12, "{q}");
    // with one layout the normalization is the single-layout fit's, whatever the input
    let one = [whole(&six)];
    let plain = Normalization::fit(&one, 20).unwrap();
    let geometry = Normalization::fit_for(&one, 20, AnchorInput::Geometry).unwrap();
    assert_eq!(geometry, plain.clone().with_geometry(&one));
    assert_eq!(
        Normalization::fit_for(&one, 20, AnchorInput::Embedding).unwrap(),
        plain
    );
    let e = train(&data, model(AnchorInput::Embedding), &cfg, false)
        .err()
        .expect("an embedding model learns one layout");
    assert!(e.to_string().contains("same anchors"), "{e}");
}

#[test]
fn a_variance_head_leaves_the_increments_as_they_were_and_is_calibrated_on_validation() {
    let _serial = one_training_at_a_time();
    use aoifusion_nn::inference::{predict, predict_displacements};
    use aoifusion_nn::model::ModelConfig;
    use aoifusion_nn::training::DISPLACEMENT_BLOCK_STEPS;
    let a = prepared("drone-lab-dense", 1);
    let v = prepared("drone-lab-dense", 2);
    let cfg = small_training(2);
    let data = TrainingData {
        train: vec![whole(&a)],
        weights: Vec::new(),
        val: whole(&v),
        extra_val: Vec::new(),
        augment: None,
    };
    let model = |displacement_variance| ModelConfig {
        displacement_variance,
        ..small_net(&a.0)
    };
    let plain = train(&data, model(false), &cfg, false).unwrap();
    let with = train(&data, model(true), &cfg, false).unwrap();
    assert!(plain.normalization.displacement.is_none());
    let cal = with.normalization.displacement.expect("calibrated");
    assert_eq!(cal.block_steps, DISPLACEMENT_BLOCK_STEPS);
    assert!(cal.validation_blocks > 0);
    assert!((cal.variance_scale - cal.validation_nees_raw / 3.0).abs() < 1e-12);
    // the per-axis NEES split the whole: each positive, together the raw NEES (f32 sums)
    let axes = cal.validation_nees_axes.expect("per-axis NEES");
    assert!(axes.iter().all(|a| a.is_finite() && *a > 0.0), "{axes:?}");
    let total: f64 = axes.iter().sum();
    assert!(
        (total - cal.validation_nees_raw).abs() < 1e-4 * cal.validation_nees_raw,
        "{axes:?} against {}",
        cal.validation_nees_raw
    );
    let g = &v.0;
    let run = |t: &aoifusion_nn::training::Trained<ModelConfig>| {
        predict(
            &t.model,
            &t.normalization,
            &g.grid,
            &g.uwb.estimate.pos_m,
            Default::default(),
            0..g.grid.len(),
            40,
            "x",
        )
        .unwrap()
        .estimate
        .pos_m
    };
    // the head reads the features detached: the increments are trained as without it
    let (p0, p1) = (run(&plain), run(&with));
    for (x, y) in p0.iter().zip(&p1) {
        match (x, y) {
            (Some(x), Some(y)) => assert_eq!(x, y),
            _ => assert_eq!(x.is_some(), y.is_some()),
        }
    }
    // the blocks' displacements are the chained positions' differences
    let blocks = predict_displacements(
        &with.model,
        &with.normalization,
        &g.grid,
        &g.uwb.estimate.pos_m,
        0..g.grid.len(),
        40,
    )
    .unwrap();
    assert_eq!(
        blocks.len(),
        (g.grid.len() - 1) / 40 * 4 + (g.grid.len() - 1) % 40 / 10
    );
    for b in &blocks {
        assert_eq!(b.to_step - b.from_step, DISPLACEMENT_BLOCK_STEPS);
        let d = p1[b.to_step].unwrap() - p1[b.from_step].unwrap();
        assert!((d - b.d_m).norm() < 1e-4);
        assert!(b.var_m2.iter().all(|v| v.is_finite() && *v > 0.0));
    }
    // a model without the head cannot give variances
    let e = predict_displacements(
        &plain.model,
        &plain.normalization,
        &g.grid,
        &g.uwb.estimate.pos_m,
        0..g.grid.len(),
        40,
    )
    .unwrap_err();
    assert!(e.to_string().contains("no variance head"), "{e}");
}
