//! `mag export --onnx`: a policy file as an ONNX model (opset 17), so that a controller runs
//! where mag does not (onnxruntime on a vehicle's computer, any ONNX runtime in a simulator).
//!
//! The graph is the policy's deterministic action, as `PolicySnapshot::mean_action` computes
//! it: inputs `obs` `[batch, obs_dim]` (and `memory` `[batch, memory_size]`, the hidden then
//! the cell state, zero at an episode start, for a recurrent policy); outputs `action`
//! `[batch, act_dim]` (and `memory_out`, to be fed back at the next step). The normaliser,
//! the hidden layers, the LSTM step and the head (the Gaussian or gSDE mean, tanh of the mean
//! for a squashed head) are plain operators: Sub, Div, Clip, Gemm, the activations, Split,
//! Mul, Add, Concat, Slice. What the model is for goes into `metadata_props` under `mag.*`.

mod proto;

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use mag_protocol::snapshot::{Activation, Head, PolicySnapshot};
use mag_protocol::spaces::{AUV_ACT_DIM, AUV_ACT_NAMES, AUV_OBS_DIM, AUV_OBS_LAYOUT};
use prost::Message;
use proto::*;

use crate::run_config::RunConfig;

#[derive(Args, Debug)]
pub struct ExportArgs {
    /// The policy file (`policy.magpol`) and the ONNX file to write.
    #[arg(long, num_args = 2, value_names = ["POLICY", "OUT"], required = true)]
    onnx: Vec<PathBuf>,
}

pub fn run(a: ExportArgs) -> anyhow::Result<()> {
    let (policy, out) = (&a.onnx[0], &a.onnx[1]);
    let snap = PolicySnapshot::load(policy)?;
    let mut meta = policy_metadata(&snap);
    meta.extend(run_metadata(policy)?);
    let bytes = model(&snap, &meta).encode_to_vec();
    std::fs::write(out, bytes).with_context(|| format!("writing {}", out.display()))?;
    println!("wrote {} ({} metadata entries)", out.display(), meta.len());
    Ok(())
}

/// What the policy file says of itself.
fn policy_metadata(s: &PolicySnapshot) -> Vec<(String, String)> {
    let head = match s.head {
        Head::Gaussian => "gaussian",
        Head::Squashed { .. } => "squashed",
        Head::StateDependent { squashed: false, .. } => "gsde",
        Head::StateDependent { squashed: true, .. } => "gsde_squashed",
    };
    let mut m = vec![
        ("mag.protocol_version", mag_protocol::codec::PROTOCOL_VERSION.to_string()),
        ("mag.policy_version", s.version.to_string()),
        ("mag.head", head.to_string()),
        ("mag.memory_size", s.memory_size().to_string()),
        ("mag.obs_dim", s.obs_dim.to_string()),
        ("mag.act_dim", s.act_dim.to_string()),
    ];
    if (s.obs_dim as usize, s.act_dim as usize) == (AUV_OBS_DIM, AUV_ACT_DIM) {
        let names: Vec<&str> = AUV_OBS_LAYOUT.iter().map(|(n, _, _)| *n).collect();
        m.push(("mag.observation_layout", names.join(",")));
        m.push(("mag.action_names", AUV_ACT_NAMES.join(",")));
        m.push(("mag.action_low", ["-1"; AUV_ACT_DIM].join(",")));
        m.push(("mag.action_high", ["1"; AUV_ACT_DIM].join(",")));
    }
    m.into_iter().map(|(k, v)| (k.to_string(), v)).collect()
}

/// The algorithm and scene of the run the policy was trained in, when it sits in its run folder.
fn run_metadata(policy: &Path) -> anyhow::Result<Vec<(String, String)>> {
    let config = policy.parent().unwrap_or(Path::new(".")).join("config.toml");
    if !config.exists() {
        return Ok(Vec::new());
    }
    let cfg = RunConfig::load(&config)?;
    let hash = mag_sim::scene::Scene::load(&cfg.scene)?.config_hash();
    let algorithm = serde_json::to_value(cfg.algorithm)?.as_str().unwrap_or_default().to_owned();
    Ok(vec![
        ("mag.algorithm".into(), algorithm),
        ("mag.scene".into(), cfg.scene.clone()),
        ("mag.scene_hash".into(), format!("{hash:016x}")),
    ])
}

/// The ONNX model of a policy.
fn model(s: &PolicySnapshot, meta: &[(String, String)]) -> ModelProto {
    ModelProto {
        ir_version: 8,
        producer_name: "mag".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        doc_string: "The deterministic action of a mag policy (see mag's src/onnx).".into(),
        graph: Some(graph(s)),
        opset_import: vec![OperatorSetIdProto { domain: String::new(), version: 17 }],
        metadata_props: meta
            .iter()
            .map(|(k, v)| StringStringEntryProto { key: k.clone(), value: v.clone() })
            .collect(),
    }
}

fn graph(s: &PolicySnapshot) -> GraphProto {
    let mut g = Builder::default();
    let (od, ad) = (s.obs_dim as i64, s.act_dim as i64);
    g.input("obs", od, "observations, in the layout of mag.observation_layout");
    let mean = g.constant("obs_mean", &[od], &s.obs_mean);
    let std = g.constant("obs_std", &[od], &s.obs_std);
    let (lo, hi) =
        (g.constant("obs_clip_lo", &[], &[-s.obs_clip]), g.constant("obs_clip_hi", &[], &[s.obs_clip]));
    let centred = g.op("Sub", &["obs", &mean]);
    let scaled = g.op("Div", &[&centred, &std]);
    let mut x = g.op("Clip", &[&scaled, &lo, &hi]);
    let mut weights = Weights { all: &s.weights, offset: 0 };
    for (i, (inputs, outputs)) in s.hidden_layers().into_iter().enumerate() {
        x = g.dense(&format!("hidden{i}"), &x, inputs, outputs, &mut weights);
        x = g.activate(s.activation, &x);
    }
    if let Some(m) = s.memory {
        let size = m.size as i64;
        g.input("memory", size, "the LSTM's hidden then cell state, zeros at an episode start");
        let inputs = s.hidden.last().map_or(od, |&h| i64::from(h));
        x = g.lstm(&x, inputs, m.units() as i64, &mut weights);
    }
    let (inputs, outputs) = s.output_layer();
    let raw = g.dense("output", &x, inputs, outputs, &mut weights);
    let action = match s.head {
        Head::Gaussian | Head::StateDependent { squashed: false, .. } => g.op("Identity", &[&raw]),
        Head::StateDependent { squashed: true, .. } => g.op("Tanh", &[&raw]),
        Head::Squashed { .. } => {
            let (start, end, axis) =
                (g.ints("mean_start", &[0]), g.ints("mean_end", &[ad]), g.ints("mean_axis", &[1]));
            let means = g.op("Slice", &[&raw, &start, &end, &axis]);
            g.op("Tanh", &[&means])
        }
    };
    g.output(&action, "action", ad, "the deterministic action, in the order of mag.action_names");
    g.graph.name = "mag_policy".into();
    g.graph
}

/// Reads the flat weights layer after layer, as the policy file stores them.
struct Weights<'a> {
    all: &'a [f32],
    offset: usize,
}

impl<'a> Weights<'a> {
    fn take(&mut self, n: usize) -> &'a [f32] {
        let out = &self.all[self.offset..self.offset + n];
        self.offset += n;
        out
    }
}

/// Adds nodes and initialisers under fresh names.
#[derive(Default)]
struct Builder {
    graph: GraphProto,
    count: usize,
}

impl Builder {
    fn fresh(&mut self, op: &str) -> String {
        self.count += 1;
        format!("{}_{}", op.to_lowercase(), self.count)
    }

    fn op(&mut self, op: &str, inputs: &[&str]) -> String {
        self.op_with(op, inputs, None)
    }

    /// A node with one output, optionally with an `axis` attribute.
    fn op_with(&mut self, op: &str, inputs: &[&str], axis: Option<i64>) -> String {
        let out = self.fresh(op);
        self.graph.node.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![out.clone()],
            name: out.clone(),
            op_type: op.into(),
            attribute: axis
                .map(|i| AttributeProto { name: "axis".into(), i, r#type: ATTRIBUTE_INT })
                .into_iter()
                .collect(),
        });
        out
    }

    fn constant(&mut self, name: &str, dims: &[i64], values: &[f32]) -> String {
        self.graph.initializer.push(TensorProto {
            dims: dims.to_vec(),
            data_type: FLOAT,
            float_data: values.to_vec(),
            name: name.into(),
            ..Default::default()
        });
        name.into()
    }

    fn ints(&mut self, name: &str, values: &[i64]) -> String {
        self.graph.initializer.push(TensorProto {
            dims: vec![values.len() as i64],
            data_type: INT64,
            int64_data: values.to_vec(),
            name: name.into(),
            ..Default::default()
        });
        name.into()
    }

    fn input(&mut self, name: &str, width: i64, doc: &str) {
        self.graph.input.push(value_info(name, width, doc));
    }

    /// Names `value` as a graph output.
    fn output(&mut self, value: &str, name: &str, width: i64, doc: &str) {
        self.graph.node.push(NodeProto {
            input: vec![value.into()],
            output: vec![name.into()],
            name: format!("{name}_out"),
            op_type: "Identity".into(),
            attribute: Vec::new(),
        });
        self.graph.output.push(value_info(name, width, doc));
    }

    /// x W + b, W `[inputs][outputs]`.
    fn dense(&mut self, name: &str, x: &str, inputs: usize, outputs: usize, w: &mut Weights) -> String {
        let weight =
            self.constant(&format!("{name}_w"), &[inputs as i64, outputs as i64], w.take(inputs * outputs));
        let bias = self.constant(&format!("{name}_b"), &[outputs as i64], w.take(outputs));
        self.op("Gemm", &[x, &weight, &bias])
    }

    fn activate(&mut self, act: Activation, x: &str) -> String {
        match act {
            Activation::Tanh => self.op("Tanh", &[x]),
            Activation::Relu => self.op("Relu", &[x]),
            Activation::Swish => {
                let gate = self.op("Sigmoid", &[x]);
                self.op("Mul", &[x, &gate])
            }
        }
    }

    /// One LSTM step from the `memory` input (see `mag_protocol::snapshot::Memory`); writes
    /// `memory_out` and returns the new hidden state.
    fn lstm(&mut self, x: &str, inputs: i64, u: i64, w: &mut Weights) -> String {
        let n = |v: i64| v as usize;
        let wx = self.constant("lstm_wx", &[inputs, 4 * u], w.take(n(inputs * 4 * u)));
        let wh = self.constant("lstm_wh", &[u, 4 * u], w.take(n(u * 4 * u)));
        let b = self.constant("lstm_b", &[4 * u], w.take(n(4 * u)));
        let halves = self.ints("memory_halves", &[u, u]);
        let state = self.split("memory", &halves, 2);
        let (h, c) = (&state[0], &state[1]);
        let from_x = self.op("Gemm", &[x, &wx, &b]);
        let from_h = self.op("MatMul", &[h, &wh]);
        let z = self.op("Add", &[&from_x, &from_h]);
        let quarters = self.ints("gate_blocks", &[u, u, u, u]);
        let gates = self.split(&z, &quarters, 4);
        let [zi, zf, zg, zo] = [&gates[0], &gates[1], &gates[2], &gates[3]];
        let (i, f, o) = (self.op("Sigmoid", &[zi]), self.op("Sigmoid", &[zf]), self.op("Sigmoid", &[zo]));
        let g = self.op("Tanh", &[zg]);
        let kept = self.op("Mul", &[&f, c]);
        let written = self.op("Mul", &[&i, &g]);
        let c_new = self.op("Add", &[&kept, &written]);
        let squashed = self.op("Tanh", &[&c_new]);
        let h_new = self.op("Mul", &[&o, &squashed]);
        let memory_out = self.op_with("Concat", &[&h_new, &c_new], Some(1));
        self.output(&memory_out, "memory_out", 2 * u, "the memory to feed back as `memory` at the next step");
        h_new
    }

    /// Splits `x` along axis 1 into `n` parts of the sizes in `sizes`.
    fn split(&mut self, x: &str, sizes: &str, n: usize) -> Vec<String> {
        let name = self.fresh("Split");
        let outputs: Vec<String> = (0..n).map(|k| format!("{name}_{k}")).collect();
        self.graph.node.push(NodeProto {
            input: vec![x.into(), sizes.into()],
            output: outputs.clone(),
            name,
            op_type: "Split".into(),
            attribute: vec![AttributeProto { name: "axis".into(), i: 1, r#type: ATTRIBUTE_INT }],
        });
        outputs
    }
}

fn value_info(name: &str, width: i64, doc: &str) -> ValueInfoProto {
    let dims = vec![
        Dimension { dim_value: None, dim_param: Some("batch".into()) },
        Dimension { dim_value: Some(width), dim_param: None },
    ];
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            tensor_type: Some(TensorType { elem_type: FLOAT, shape: Some(TensorShapeProto { dim: dims }) }),
        }),
        doc_string: doc.into(),
    }
}
