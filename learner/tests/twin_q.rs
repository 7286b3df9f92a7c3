//! The batched twin critic computes each Q as its own network would, and keeps the two apart.

use burn::module::Module;
use mag_learner::config::NetConfig;
use mag_learner::nets;
use mag_learner::tensors::{matrix, values};
use mag_learner::twin_q::TwinQ;
use mag_protocol::snapshot::Activation;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const INPUTS: usize = 6;
const ROWS: usize = 17;

fn reference(layers: &[(Vec<f32>, Vec<f32>)], x: &[f32], act: Activation) -> Vec<f64> {
    let mut out = Vec::new();
    for row in x.chunks(INPUTS) {
        let mut h: Vec<f64> = row.iter().map(|&v| f64::from(v)).collect();
        for (i, (w, b)) in layers.iter().enumerate() {
            let width = b.len();
            let mut next: Vec<f64> = b.iter().map(|&v| f64::from(v)).collect();
            for (k, hk) in h.iter().enumerate() {
                for (j, n) in next.iter_mut().enumerate() {
                    *n += hk * f64::from(w[k * width + j]);
                }
            }
            if i + 1 < layers.len() {
                for n in &mut next {
                    *n = match act {
                        Activation::Tanh => n.tanh(),
                        Activation::Relu => n.max(0.0),
                        Activation::Swish => *n / (1.0 + (-*n).exp()),
                    };
                }
            }
            h = next;
        }
        out.push(h[0]);
    }
    out
}

#[test]
fn each_q_is_its_own_network_and_min_takes_the_smaller() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for act in [Activation::Tanh, Activation::Relu, Activation::Swish] {
        let cfg = NetConfig { hidden: vec![24, 16], activation: act, ..NetConfig::default() };
        let (twin, device) = nets::seeded(4, |d| TwinQ::new(INPUTS, &cfg, d));
        let x: Vec<f32> = (0..ROWS * INPUTS).map(|_| rng.random_range(-3.0..3.0)).collect();
        let q = twin.valid().forward(matrix(x.clone(), ROWS, INPUTS, &device.clone().inner()), act);
        assert_eq!(q.dims(), [2, ROWS, 1]);
        let both = values(q.clone());
        let (q1, q2) = (reference(&twin.layer_values(0), &x, act), reference(&twin.layer_values(1), &x, act));
        for (i, (a, b)) in q1.iter().zip(&q2).enumerate() {
            assert!((f64::from(both[i]) - a).abs() < 1e-5, "{act:?} Q1 row {i}: {} vs {a}", both[i]);
            assert!(
                (f64::from(both[ROWS + i]) - b).abs() < 1e-5,
                "{act:?} Q2 row {i}: {} vs {b}",
                both[ROWS + i]
            );
        }
        assert!(q1.iter().zip(&q2).any(|(a, b)| (a - b).abs() > 1e-3), "{act:?}: both networks start alike");
        let min = values(TwinQ::min(q.clone()));
        let first = values(TwinQ::first(q));
        for i in 0..ROWS {
            assert_eq!(min[i], both[i].min(both[ROWS + i]));
            assert_eq!(first[i], both[i]);
        }
    }
}

#[test]
fn a_loss_on_q1_alone_leaves_q2_without_gradient() {
    let cfg = NetConfig { hidden: vec![8], activation: Activation::Tanh, ..NetConfig::default() };
    let (twin, device) = nets::seeded(5, |d| TwinQ::new(INPUTS, &cfg, d));
    let x = matrix((0..ROWS * INPUTS).map(|i| (i as f32 * 0.37).sin()).collect(), ROWS, INPUTS, &device);
    let loss = TwinQ::first(twin.forward(x, Activation::Tanh)).powi_scalar(2).mean();
    let grads = loss.backward();
    for l in &twin.layers {
        let g = values(l.weight.val().grad(&grads).expect("a weight gradient"));
        let half = g.len() / 2;
        assert!(g[..half].iter().any(|v| *v != 0.0), "Q1 got no gradient");
        assert!(g[half..].iter().all(|v| *v == 0.0), "Q2 got a gradient from Q1's loss");
    }
}
