use burn::prelude::*;
use mag_learner::config::NetConfig;
use mag_learner::nets::{Mlp, matrix};
use mag_protocol::snapshot::Activation;
use std::time::Instant;
fn main() {
    let d = Device::flex().autodiff();
    let base = Device::flex();
    let net = NetConfig { hidden: vec![256, 256], activation: Activation::Relu, ..NetConfig::default() };
    let m = Mlp::new(25, &net, &d);
    let x: Vec<f32> = (0..128 * 25).map(|i| (i as f32).sin()).collect();
    let n = 200;
    let t = Instant::now();
    for _ in 0..n {
        let y = m.forward(matrix(x.clone(), 128, 25, &d), Activation::Relu);
        let _ = y.sum().into_scalar::<f32>();
    }
    println!("fwd autodiff {:.3} ms", t.elapsed().as_secs_f64() * 1e3 / n as f64);
    let t = Instant::now();
    for _ in 0..n {
        let y = m.forward(matrix(x.clone(), 128, 25, &d), Activation::Relu);
        let g = y.sum().backward();
        drop(g);
    }
    println!("fwd+bwd {:.3} ms", t.elapsed().as_secs_f64() * 1e3 / n as f64);
    let p = m.valid();
    let t = Instant::now();
    for _ in 0..n {
        let y = p.forward(matrix(x.clone(), 128, 25, &base), Activation::Relu);
        let _ = y.sum().into_scalar::<f32>();
    }
    println!("fwd plain {:.3} ms", t.elapsed().as_secs_f64() * 1e3 / n as f64);
    let t = Instant::now();
    for _ in 0..n {
        let _v = m.valid();
    }
    println!("valid {:.3} ms", t.elapsed().as_secs_f64() * 1e3 / n as f64);
    let a = Tensor::<2>::ones([256, 256], &base);
    let b = Tensor::<2>::ones([256, 256], &base);
    let t = Instant::now();
    for _ in 0..n {
        let c = a.clone().mul_scalar(0.99) + b.clone().mul_scalar(0.01);
        let _ = c.slice([0..1, 0..1]).into_scalar::<f32>();
    }
    println!("polyak one 256x256 {:.3} ms", t.elapsed().as_secs_f64() * 1e3 / n as f64);
    let t = Instant::now();
    for _ in 0..n {
        let c = a.clone().matmul(b.clone());
        let _ = c.slice([0..1, 0..1]).into_scalar::<f32>();
    }
    println!("matmul 256^3 {:.3} ms", t.elapsed().as_secs_f64() * 1e3 / n as f64);
    let a1 = Tensor::<2>::ones([128, 256], &base);
    let t = Instant::now();
    for _ in 0..n {
        let c = a1.clone().matmul(b.clone());
        let _ = c.slice([0..1, 0..1]).into_scalar::<f32>();
    }
    println!("matmul 128x256x256 {:.3} ms", t.elapsed().as_secs_f64() * 1e3 / n as f64);
}
