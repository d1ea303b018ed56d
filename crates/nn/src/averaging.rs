//! An exponential moving average of a network's weights (Polyak averaging). The validation
//! endpoint error of the raw weights jumps by metres between epochs at the learning rate
//! training stops at; the average follows the same path with the step-to-step noise smoothed
//! out, and it is what training validates and keeps.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::prelude::*;

/// Flattened copies of a module's float parameters, in visiting order.
struct Collect(Vec<Tensor<1>>);

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val();
        let n = t.shape().num_elements();
        self.0.push(t.reshape([n]));
    }
}

/// Replaces each float parameter p by decay p + (1 - decay) q, q the next collected one.
struct Blend {
    current: std::vec::IntoIter<Tensor<1>>,
    decay: f64,
}

impl ModuleMapper for Blend {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let q = self
            .current
            .next()
            .expect("the average and the network have the same parameters");
        let decay = self.decay;
        param.map(|p| {
            let dims = p.dims();
            p * decay + q.reshape(dims) * (1.0 - decay)
        })
    }
}

/// The running average after `updates` earlier updates, moved towards `current`:
/// decay_t average + (1 - decay_t) current with decay_t = min(decay, (1 + t) / (10 + t)), so
/// that the first updates do not tie the average to the initial weights.
pub fn update<M: Module>(average: M, current: &M, decay: f64, updates: usize) -> M {
    let t = updates as f64;
    let decay = decay.min((1.0 + t) / (10.0 + t));
    let mut collect = Collect(Vec::new());
    current.visit(&mut collect);
    average.map(&mut Blend {
        current: collect.0.into_iter(),
        decay,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};

    fn weights(m: &Linear) -> Vec<f32> {
        m.weight.val().into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn the_average_moves_by_one_minus_decay_towards_the_current_weights() {
        let device = Device::flex();
        let a = LinearConfig::new(3, 2).init(&device);
        let b = LinearConfig::new(3, 2).init(&device);
        let (wa, wb) = (weights(&a), weights(&b));
        // after many updates the decay is the configured one
        let avg = update(a.clone(), &b, 0.9, 1000);
        for ((x, y), z) in wa.iter().zip(&wb).zip(weights(&avg)) {
            assert!((0.9 * x + 0.1 * y - z).abs() < 1e-6);
        }
        // the first update mostly takes the current weights (decay 1/10)
        let first = update(a, &b, 0.9, 0);
        for ((x, y), z) in wa.iter().zip(&wb).zip(weights(&first)) {
            assert!((0.1 * x + 0.9 * y - z).abs() < 1e-6);
        }
        // averaging a network with itself changes nothing (up to rounding)
        let same = update(b.clone(), &b, 0.9, 5);
        for (x, y) in weights(&same).iter().zip(&wb) {
            assert!((x - y).abs() < 1e-6);
        }
    }
}
