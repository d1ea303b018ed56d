//! The GPU backend (`--features wgpu`) computes what the CPU computes: the same model and
//! batch give the same increments and gate weights on both. Built only with the feature; it
//! needs a wgpu adapter (a software one, such as Mesa's llvmpipe, will do, slowly).
#![cfg(feature = "wgpu")]

use aoifusion_nn::bench::{aoi_config, synthetic_batch, BenchShape};
use aoifusion_nn::data::Batch;
use aoifusion_nn::device::{compute_device, is_flex, select, ComputeDevice};
use aoifusion_nn::training::{NetConfig, WindowNet};
use burn::prelude::*;

fn moved(b: &Batch, device: &Device) -> Batch {
    let m = |t: &Tensor<3>| t.clone().to_device(device);
    Batch {
        context: b.context,
        imu: m(&b.imu),
        range: m(&b.range),
        rate: m(&b.rate),
        aoi: m(&b.aoi),
        mask: m(&b.mask),
        avail: m(&b.avail),
        uwb_pos: m(&b.uwb_pos),
        target: m(&b.target),
    }
}

fn max_diff(a: Tensor<3>, b: Tensor<3>) -> f32 {
    let (a, b) = (
        a.into_data().try_to_vec::<f32>().unwrap(),
        b.into_data().try_to_vec::<f32>().unwrap(),
    );
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn the_wgpu_backend_gives_the_cpus_increments_and_gates() {
    select(ComputeDevice::Wgpu).expect("a wgpu adapter");
    let gpu = compute_device();
    assert!(!is_flex(&gpu));
    let cpu = Device::flex();
    let s = BenchShape {
        batch: 3,
        window: 16,
        anchors: 4,
        hidden: 8,
        context: 4,
    };
    cpu.seed(3);
    let model = aoi_config(&s).build(&cpu);
    let batch = synthetic_batch(&s, &cpu);
    let (dp_cpu, alpha_cpu) = model.increments(&batch);
    let model_gpu = model.to_device(&gpu);
    let (dp_gpu, alpha_gpu) = model_gpu.increments(&moved(&batch, &gpu));
    let d_dp = max_diff(dp_cpu, dp_gpu);
    let d_alpha = max_diff(alpha_cpu.unwrap(), alpha_gpu.unwrap());
    eprintln!("max |cpu - gpu|: increments {d_dp:e} m, alpha {d_alpha:e}");
    assert!(d_dp < 1e-4 && d_alpha < 1e-4, "{d_dp} {d_alpha}");
}
