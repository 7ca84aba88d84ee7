//! Writes the seed corpus of every fuzz target (`fuzz/corpus/<target>/`) from the project's own
//! data and emitters: the model cards in `models/` shrunk to tiny networks with weights
//! generated here, the calibrations in `calibration/`, the rig configs in `docs/rigs/`, the
//! `robocap.toml` examples of `docs/deployment.md`, a short simulated pour and grasp, and
//! the byte streams of the simulated devices and of the protocol emitters.
//!
//! `cargo run --example fuzz_seeds` (from the repository root), then minimise with
//! `cargo +nightly fuzz cmin <target>` (docs/fuzzing.md). Deterministic: the same tree gives
//! the same files.

use anyhow::{ensure, Context, Result};
use robocap::bc::{BcCard, BcModel};
use robocap::classify::model::{ClassifierModel, ClassifierNet};
use robocap::classify::slurp::SlurpNet;
use robocap::classify::{ClassifierCard, ClassifierNetwork};
use robocap::dataset::Trial;
use robocap::nn::ResidualMlp;
use robocap::proto::scale::{emit_and, emit_hx711, emit_hx711_banner, emit_ohaus, emit_sbi};
use robocap::proto::teensy::text::TextSample;
use robocap::proto::teensy::{TeensyFrame, PERIOD_US};
use robocap::proto::xarm::frame::HEARTBEAT;
use robocap::proto::xarm::modbus::{RtuError, RtuRequest, RtuResponse};
use robocap::proto::xarm::{Header, RealReport, Reply, ReplyBody, Request, Status};
use robocap::pwp::{PwpCard, PwpModel};
use robocap::rig::teensy::{TeensyClock, TeensyDevice};
use robocap::rng::Rng;
use robocap::sim::{simulate_grasp, simulate_pour, GraspSimConfig, PourSimConfig};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Writes `fuzz/corpus/<target>/<name>`.
struct Corpus {
    root: PathBuf,
    written: usize,
}

impl Corpus {
    fn put(&mut self, target: &str, name: &str, bytes: &[u8]) -> Result<()> {
        let dir = self.root.join(target);
        std::fs::create_dir_all(&dir)?;
        std::fs::write(dir.join(name), bytes).with_context(|| format!("{target}/{name}"))?;
        self.written += 1;
        Ok(())
    }
}

/// Joins files into one input, NUL-separated (how the file-level targets take several files).
fn joined(parts: &[&[u8]]) -> Vec<u8> {
    parts.join(&0u8)
}

/// Shortens every array of a card's training record to two entries and drops long metric
/// histories: a seed needs the card's shape, not its bookkeeping.
fn trim_bookkeeping(card: &mut Value) {
    if let Some(Value::Object(training)) = card.get_mut("training") {
        for v in training.values_mut() {
            if let Value::Array(a) = v {
                a.truncate(2);
            }
        }
    }
    if let Some(Value::Object(split)) = card.get_mut("split") {
        for v in split.values_mut() {
            if let Value::Array(a) = v {
                a.truncate(2);
            }
        }
    }
    if let Some(m) = card.get_mut("metrics") {
        *m = Value::Object(Default::default());
    }
}

/// A residual-MLP card (PWP, BC) with its network shrunk to 3 wide, 1 block, a 2-d embedding:
/// the same inputs and outputs, a weight file of a few kilobytes.
fn tiny_mlp_card(mut card: Value) -> Value {
    trim_bookkeeping(&mut card);
    card["architecture"]["hidden"] = 3.into();
    card["architecture"]["blocks"] = 1.into();
    card["architecture"]["embedding"]["dim"] = 2.into();
    card
}

fn read_card(root: &Path, rel: &str) -> Result<Value> {
    let text = std::fs::read_to_string(root.join(rel)).with_context(|| rel.to_owned())?;
    Ok(serde_json::from_str(&text)?)
}

/// Saves a model with `save` into a scratch folder and returns card and weights as one input.
fn saved(dir: &Path, save: impl FnOnce(&Path) -> Result<()>) -> Result<Vec<u8>> {
    let weights = dir.join("seed.safetensors");
    save(&weights)?;
    let card = std::fs::read(weights.with_extension("json"))?;
    let bytes = std::fs::read(&weights)?;
    Ok(joined(&[&card, &bytes]))
}

fn model_cards(root: &Path, out: &mut Corpus) -> Result<()> {
    let tmp = tempfile::tempdir()?;
    let mut rng = Rng::seed_from_u64(15);
    for (name, rel) in [
        ("pwp", "models/pwp.json"),
        ("pwp-cv0", "models/pwp-cv/fold-0.json"),
    ] {
        let Ok(card) = read_card(root, rel) else {
            continue;
        };
        let card: PwpCard = serde_json::from_value(tiny_mlp_card(card))?;
        let model = PwpModel {
            mlp: ResidualMlp::init(card.architecture, &mut rng),
            card,
        };
        let input = saved(tmp.path(), |p| Ok(model.save(p)?))?;
        out.put("model_card", name, &input)?;
    }
    let card: BcCard = serde_json::from_value(tiny_mlp_card(read_card(root, "models/bc.json")?))?;
    let model = BcModel {
        mlp: ResidualMlp::init(card.architecture, &mut rng),
        card,
    };
    out.put(
        "model_card",
        "bc",
        &saved(tmp.path(), |p| Ok(model.save(p)?))?,
    )?;

    for stem in ["robocap-day", "slurp-day"] {
        let mut card = read_card(root, &format!("models/classify/{stem}.json"))?;
        trim_bookkeeping(&mut card);
        // Two samples of two containers and two substances: a tiny network of the same kind.
        let samples = 2;
        card["samples"] = samples.into();
        card["classes"]["containers"] = serde_json::json!(["glass", "pp"]);
        card["classes"]["substances"] = serde_json::json!(["rice", "water"]);
        let gradient = card["network"]["kind"] == "slurp";
        let inputs = samples * 10 * if gradient { 2 } else { 1 };
        for key in ["mean", "std"] {
            if let Some(Value::Array(a)) = card["normalization"].get_mut(key) {
                a.truncate(inputs);
            }
        }
        if gradient {
            card["network"]["inputs"] = inputs.into();
            card["network"]["hidden"] = serde_json::json!([3, 3, 2]);
            card["network"]["containers"] = 2.into();
            card["network"]["substances"] = 2.into();
        } else {
            let a = &mut card["network"]["architecture"];
            a["inputs"] = inputs.into();
            a["hidden"] = 3.into();
            a["blocks"] = 1.into();
            a["outputs"] = 4.into();
        }
        let card: ClassifierCard = serde_json::from_value(card)?;
        let net = match &card.network {
            ClassifierNetwork::Robocap { architecture } => {
                ClassifierNet::Robocap(ResidualMlp::init(*architecture, &mut rng))
            }
            ClassifierNetwork::Slurp(spec) => {
                ClassifierNet::Slurp(SlurpNet::init(spec.clone(), &mut rng))
            }
        };
        let model = ClassifierModel { net, card };
        model.check()?;
        out.put(
            "model_card",
            stem,
            &saved(tmp.path(), |p| Ok(model.save(p)?))?,
        )?;
    }
    Ok(())
}

/// Every `.toml` file directly in `dir`, as `(file name, text)`, sorted.
fn tomls(dir: &Path) -> Result<Vec<(String, Vec<u8>)>> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| dir.display().to_string())? {
        let path = entry?.path();
        if path.extension().is_some_and(|e| e == "toml") {
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            files.push((name, std::fs::read(&path)?));
        }
    }
    files.sort();
    Ok(files)
}

fn configs(root: &Path, out: &mut Corpus) -> Result<()> {
    for sub in [
        "calibration",
        "calibration/pp-cup-modelled",
        "calibration/sim",
    ] {
        for (name, text) in tomls(&root.join(sub))? {
            let tag = sub.replace('/', "-");
            out.put("owe_calibration", &format!("{tag}-{name}"), &text)?;
        }
    }
    for (name, text) in tomls(&root.join("docs/rigs"))? {
        out.put("rig_config", &name, &text)?;
    }
    out.put("rig_config", "default.toml", b"")?;
    // The documented robocap.toml (every key, with its default), and a minimal one.
    let doc = std::fs::read_to_string(root.join("docs/deployment.md"))?;
    let mut blocks = 0;
    for block in doc.split("```toml\n").skip(1) {
        let block = block.split("```").next().unwrap_or("");
        if block.contains("[devices]") {
            blocks += 1;
            out.put(
                "robocap_toml",
                &format!("deployment-{blocks}.toml"),
                block.as_bytes(),
            )?;
        }
    }
    ensure!(blocks > 0, "docs/deployment.md has no robocap.toml example");
    out.put(
        "robocap_toml",
        "minimal.toml",
        b"[devices]\nteensy0 = \"/dev/robocap-teensy0\"\nteensy1 = \"t1\"\narm = \"127.0.0.1\"\n\
          [realtime]\ncore = 0\n[control]\nforward_deg_s = 6.0\n",
    )?;
    Ok(())
}

fn trials(out: &mut Corpus) -> Result<()> {
    let pour = PourSimConfig {
        record_s: 0.3,
        ..PourSimConfig::default()
    };
    let grasp = GraspSimConfig::default();
    for (name, mut trial) in [
        ("pour", simulate_pour(&pour)),
        ("grasp", simulate_grasp(&grasp)),
    ] {
        // A few rows are enough to show every column.
        let keep = trial.capacitance.len().min(12);
        trial.capacitance.t_s.truncate(keep);
        trial.capacitance.counts.truncate(keep);
        for column in &mut trial.capacitance.extra.values {
            column.truncate(keep);
        }
        let files = trial.to_files(Path::new("trials/seed"))?;
        let mut parts: Vec<&[u8]> = vec![files.meta.as_bytes(), files.capacitance.as_bytes()];
        parts.extend(files.weight.as_deref().map(str::as_bytes));
        if files.weight.is_some() {
            parts.extend(files.arm.as_deref().map(str::as_bytes));
        }
        out.put("dataset_trial", name, &joined(&parts))?;
        // The same trial without its optional files.
        out.put(
            "dataset_trial",
            &format!("{name}-required-only"),
            &joined(&[files.meta.as_bytes(), files.capacitance.as_bytes()]),
        )?;
        let _ = Trial::parse("seed".into(), Path::new("trials/seed"), &files)?;
    }
    Ok(())
}

fn teensy(out: &mut Corpus) -> Result<()> {
    // The simulated board's frames: 40 samples, from boot and near the micros() wrap.
    for (name, seed) in [("sim-board", 1u64), ("sim-board-2", 2)] {
        let mut board =
            TeensyDevice::new(0, TeensyClock::new(Rng::seed_from_u64(seed)), &[], &[], 0.0);
        let mut bytes = Vec::new();
        for k in 0..40 {
            let t = f64::from(k) * 0.01;
            bytes.extend_from_slice(&board.frame(t, [600 + k as u16, 640, 760, 0xFFFF, 0x00FF]));
        }
        out.put("teensy_binary", name, &bytes)?;
    }
    let mut wrap = Vec::new();
    for k in 0..40u32 {
        let frame = TeensyFrame {
            counts: [0xFFFF, 0xFF00 | k as u16, 700, 0x01FF, 512],
            micros: (u32::MAX - 200_000).wrapping_add(k * PERIOD_US),
        };
        wrap.extend_from_slice(&frame.to_bytes());
        if k % 9 == 4 {
            wrap.extend_from_slice(&[0xFF, 0xFF, 0x13, 0xFF]);
        }
    }
    out.put("teensy_binary", "wrap-with-garbage", &wrap)?;

    // Generator seeds (teensy_grid): flags, t0, generator seed, chunking seed, then operations.
    let mut g = Rng::seed_from_u64(3);
    for (name, flags, ops) in [
        ("clean", 0u8, vec![7u8, 60, 7, 60]),
        (
            "wrap-ff-rich",
            3,
            vec![7, 40, 5, 20, 200, 7, 30, 6, 3, 1, 7, 30],
        ),
        (
            "mid-frame-noisy",
            4,
            vec![0, 1, 5, 40, 128, 2, 4, 3, 6, 10, 0, 7, 20, 5, 8, 255, 7, 20],
        ),
        (
            "wrap-losses",
            1,
            vec![7, 10, 4, 4, 0, 1, 2, 6, 16, 2, 7, 20, 6, 2, 1, 7, 20],
        ),
    ] {
        let mut bytes = vec![flags];
        bytes.extend_from_slice(&(g.next_u64() as u32).to_le_bytes());
        bytes.extend_from_slice(&g.next_u64().to_le_bytes());
        bytes.extend_from_slice(&g.next_u64().to_le_bytes());
        bytes.extend_from_slice(&ops);
        out.put("teensy_grid", name, &bytes)?;
    }

    let mut text = b"c1,c2,c3,c4,c5\r\n".to_vec();
    let mut buf = [0u8; 96];
    for k in 0..8u32 {
        let seven = TextSample {
            seq: (k % 2 == 0).then_some(k),
            micros: (k % 2 == 0).then_some((u32::MAX - 20_000).wrapping_add(k * PERIOD_US)),
            counts: [600, 65_535, 0, 777, 8 * k as u16],
        };
        let n = seven.emit(&mut buf).expect("fits");
        text.extend_from_slice(&buf[..n]);
    }
    text.extend_from_slice(b"1,2,3\n 4 , 5,6,7,8\r99999999999,1,1,1,1,1,1\n");
    out.put("teensy_text", "lines", &text)?;
    Ok(())
}

fn scale(out: &mut Corpus) -> Result<()> {
    let mut bytes = Vec::new();
    let mut buf = [0u8; 96];
    let n = emit_hx711_banner(&mut buf).expect("the banner fits 96 bytes");
    bytes.extend_from_slice(&buf[..n]);
    for (k, g) in [0.0, 12.34, -0.1, 149.96, 1e9].into_iter().enumerate() {
        let stable = k % 2 == 0;
        for emit in [
            |g, _, _, b: &mut [u8]| emit_hx711(g, b),
            emit_and as fn(f64, bool, u8, &mut [u8]) -> _,
            emit_sbi,
            emit_ohaus,
        ] {
            if let Ok(n) = emit(g, stable, 2, &mut buf) {
                bytes.extend_from_slice(&buf[..n]);
            }
        }
    }
    bytes.extend_from_slice(b"grams:nan\r\nOL,+9999999 g\r\nN     +    12.34 g  \r\n");
    out.put("scale_lines", "emitters", &bytes)?;
    // The simulated HX711 sketch (with its garbage lines).
    let mut device = robocap::rig::scale::ScaleDevice::new(Rng::seed_from_u64(4), 0.3, Vec::new());
    let mut sim = robocap::rig::scale::banner();
    let mut line = Vec::new();
    for k in 0..20 {
        device.line(f64::from(k) * 0.1, f64::from(k) * 1.7, &mut line);
        sim.extend_from_slice(&line);
    }
    out.put("scale_lines", "sim-hx711", &sim)?;
    Ok(())
}

fn xarm(out: &mut Corpus) -> Result<()> {
    let h = Header::private(7);
    let pdu = [8u8, 0x03, 0x07, 0x02, 0x00, 0x02];
    let speeds = [0.1, 0.0, -0.2, 0.0, 0.0, 0.0, 0.157];
    let requests = [
        Request::GetVersion,
        Request::MotionEnable {
            servo: 8,
            enable: true,
        },
        Request::SetState(0),
        Request::GetState,
        Request::GetErrWarn,
        Request::CleanError,
        Request::SetMode {
            mode: 4,
            detection: Some(0),
        },
        Request::GetJointPos,
        Request::VcSetJointVelocity {
            speeds,
            sync: true,
            duration: Some(0.1),
        },
        Request::VcSetJointVelocity {
            speeds,
            sync: false,
            duration: None,
        },
        Request::Rs485Rtu {
            host_id: 9,
            pdu: &pdu,
        },
        Request::ToolWrite16 {
            host_id: 9,
            addr: 0x1A0B,
            value: 11.0,
        },
        Request::ToolRead16 {
            host_id: 9,
            addr: 0x0A0B,
        },
    ];
    let rtu = [8u8, 0x03, 0x04, 0x00, 0x00, 0x01, 0xF4];
    let replies = [
        ReplyBody::Version(b"xArm7,7,XI1304,AC1303,v1.10.0"),
        ReplyBody::Ack { register: 12 },
        ReplyBody::State(2),
        ReplyBody::CmdNum(3),
        ReplyBody::ErrWarn { error: 0, warn: 0 },
        ReplyBody::JointPos(speeds),
        ReplyBody::Rs485Rtu {
            host_id: 9,
            pdu: &rtu,
        },
        ReplyBody::ToolRead16(11),
    ];
    let mut buf = [0u8; 256];
    let mut stream = HEARTBEAT.to_vec();
    for r in &requests {
        let n = r.emit(h, &mut buf)?;
        stream.extend_from_slice(&buf[..n]);
    }
    out.put("xarm_command", "requests", &stream)?;
    let mut stream = Vec::new();
    for (k, body) in replies.into_iter().enumerate() {
        let status = Status(if k == 2 { Status::NOT_READY } else { 0 });
        let n = Reply { status, body }.emit(h, &mut buf)?;
        stream.extend_from_slice(&buf[..n]);
    }
    out.put("xarm_command", "replies", &stream)?;

    let mut reports = Vec::new();
    let mut report = RealReport {
        state: 1,
        mode: 4,
        cmd_num: 2,
        joint_angles: speeds,
        ..RealReport::default()
    };
    let n = report.emit(&mut buf)?;
    reports.extend_from_slice(&buf[..n]);
    report.force_torque = Some(Default::default());
    let n = report.emit(&mut buf)?;
    reports.extend_from_slice(&buf[..n]);
    out.put("xarm_report", "real-and-ft", &reports)?;

    let values = [0x00u8, 0x01, 0x01, 0xF4];
    // Each frame as a closure writing it into a buffer (ADU with CRC, or a bare PDU).
    type Emit<'a> = Box<dyn Fn(&mut [u8]) -> Result<usize, RtuError> + 'a>;
    let frames: [(&str, Emit); 4] = [
        (
            "read-request",
            Box::new(|b| {
                RtuRequest::ReadHolding {
                    slave: 8,
                    addr: 0x0702,
                    count: 2,
                }
                .emit_adu(b)
            }),
        ),
        (
            "write-request",
            Box::new(|b| {
                RtuRequest::WriteMultiple {
                    slave: 8,
                    addr: 0x0700,
                    values: &values,
                }
                .emit_adu(b)
            }),
        ),
        (
            "read-response",
            Box::new(|b| {
                RtuResponse::ReadHolding {
                    slave: 8,
                    values: &values,
                }
                .emit_adu(b)
            }),
        ),
        (
            "exception",
            Box::new(|b| {
                RtuResponse::Exception {
                    slave: 8,
                    function: 0x10,
                    code: 2,
                }
                .emit(b)
            }),
        ),
    ];
    let mut rtus = Vec::new();
    for (name, emit) in frames {
        let n = emit(&mut buf)?;
        rtus.push((name, buf[..n].to_vec()));
    }
    for (name, bytes) in rtus {
        out.put("modbus", name, &bytes)?;
    }
    Ok(())
}

/// Issue 15, item 1: the shipped PWP card with absurd sizes (once a 3 TB allocation that
/// aborted, and a hang), beside a tiny weight file; kept in `fuzz/reproducers/model_card/`.
fn card_reproducers(root: &Path) -> Result<()> {
    let dir = root.join("fuzz/reproducers/model_card");
    std::fs::create_dir_all(&dir)?;
    let weights = std::fs::read(root.join("fuzz/corpus/model_card/pwp"))?;
    let weights = &weights[weights.iter().position(|&b| b == 0).unwrap() + 1..];
    for (name, field, value) in [
        (
            "issue-15-item-1-hidden",
            "hidden",
            Value::from(4_294_967_297u64),
        ),
        (
            "issue-15-item-1-blocks",
            "blocks",
            Value::from(1_000_000_000_000u64),
        ),
    ] {
        let mut card = read_card(root, "models/pwp.json")?;
        trim_bookkeeping(&mut card);
        card["architecture"][field] = value;
        let text = serde_json::to_string_pretty(&card)?;
        std::fs::write(dir.join(name), joined(&[text.as_bytes(), weights]))?;
    }
    Ok(())
}

fn main() -> Result<()> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut out = Corpus {
        root: root.join("fuzz/corpus"),
        written: 0,
    };
    model_cards(&root, &mut out)?;
    configs(&root, &mut out)?;
    trials(&mut out)?;
    teensy(&mut out)?;
    scale(&mut out)?;
    xarm(&mut out)?;
    card_reproducers(&root)?;
    println!("{} seeds under {}", out.written, out.root.display());
    Ok(())
}
