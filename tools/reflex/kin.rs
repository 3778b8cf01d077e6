//! `reflex kin`: the kinematics of the arm files, for checking the math
//! against one's own tools. Results are JSON on stdout; lengths in the arm
//! file's unit, angles in degrees.

use std::io::{BufRead, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{ArgGroup, Args, Subcommand};
use nalgebra::{
    Isometry3, Matrix3, Rotation3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3,
};
use reflex_kinematics::merlin_ik::{
    Elbow, IkSolutions, MerlinIk, MerlinJoints, Reachability, Shoulder, Wrist,
};
use reflex_kinematics::{
    ArmChain, ArmSpec, PreparedChain, SingularValues6, condition_number, euler_zyx_from_matrix,
    manipulability, rotation_from_euler_zyx,
};
use serde::{Deserialize, Serialize};

use crate::usage_error;

#[derive(Args, Debug)]
pub struct KinArgs {
    #[command(subcommand)]
    command: KinCommand,
}

#[derive(Subcommand, Debug)]
enum KinCommand {
    /// Forward pose ⁰_Wrist T, Jacobian J0, Z-Y-X Euler angles, condition
    /// number and manipulability (of J0 as printed) at given joint angles.
    Fk(FkArgs),
    /// All inverse-pose solutions of a Merlin-structured arm for a Wrist pose
    /// in frame 0, within limits, nearest to --current-deg first.
    Ik(IkArgs),
}

#[derive(Args, Debug)]
#[command(group(ArgGroup::new("input").required(true).args(["deg", "jsonl"])))]
struct FkArgs {
    /// Arm name (config/arms/ARM.toml under the working directory) or a path.
    arm: String,
    /// Joint variables θ1 … θn in degrees (DH offsets excluded).
    #[arg(long, num_args = 1.., allow_negative_numbers = true, value_name = "Q")]
    deg: Vec<String>,
    /// Read JSON lines {"q_deg": [...]} from stdin; write one result per line.
    #[arg(long)]
    jsonl: bool,
}

#[derive(Args, Debug)]
struct IkArgs {
    /// Arm name (config/arms/ARM.toml under the working directory) or a path.
    arm: String,
    /// Pose JSON file, or - for stdin: {"T": [[4×4]]} (length in the arm
    /// file's unit) or {"position": [x, y, z], "euler_zyx_deg": [γ, β, α]}.
    #[arg(long, value_name = "FILE_OR_-")]
    pose_json: String,
    /// Current joint angles θ1 … θ6 in degrees, to sort solutions by distance.
    #[arg(long, num_args = 1.., allow_negative_numbers = true, value_name = "Q")]
    current_deg: Option<Vec<String>>,
}

pub fn run(args: KinArgs) -> Result<()> {
    match args.command {
        KinCommand::Fk(fk) => run_fk(fk),
        KinCommand::Ik(ik) => run_ik(ik),
    }
}

/// `ARM` is a path when it contains a `/` or ends in `.toml`, else a name
/// under `config/arms/`.
fn arm_path(arm: &str) -> PathBuf {
    if arm.contains('/') || arm.ends_with(".toml") {
        PathBuf::from(arm)
    } else {
        Path::new("config").join("arms").join(format!("{arm}.toml"))
    }
}

fn load_arm(arm: &str) -> Result<ArmSpec> {
    let path = arm_path(arm);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            usage_error!("unknown arm '{arm}': {} not found", path.display())
        } else {
            usage_error!("cannot read arm file {}: {e}", path.display())
        }
    })?;
    ArmSpec::from_toml_str(&text, &path.display().to_string()).map_err(|e| usage_error!("{e}"))
}

fn parse_degrees(values: &[String], what: &str) -> Result<Vec<f64>> {
    values
        .iter()
        .enumerate()
        .map(|(i, text)| {
            let v: f64 = text
                .trim()
                .parse()
                .map_err(|_| usage_error!("{what} value {}: '{text}' is not a number", i + 1))?;
            if !v.is_finite() {
                return Err(usage_error!(
                    "{what} value {}: '{text}' is not finite",
                    i + 1
                ));
            }
            Ok(v)
        })
        .collect()
}

/// One `fk` result; field order is the output order.
#[derive(Serialize)]
struct FkOutput<'a> {
    arm: &'a str,
    q_deg: &'a [f64],
    #[serde(rename = "T")]
    t: [[f64; 4]; 4],
    #[serde(rename = "J0")]
    j0: Vec<Vec<f64>>,
    euler_zyx_deg: [f64; 3],
    /// `null` when J0 is exactly singular (infinite condition number).
    cond: Option<f64>,
    manipulability: f64,
    within_limits: bool,
}

/// The arm's chain, prepared once for every evaluation.
enum Prepared {
    Six(PreparedChain<6>),
    Seven(PreparedChain<7>),
}

/// Evaluates one arm at joint angles given in degrees.
struct FkEvaluator<'a> {
    spec: &'a ArmSpec,
    chain: Prepared,
}

impl<'a> FkEvaluator<'a> {
    fn new(spec: &'a ArmSpec) -> Self {
        let chain = match &spec.chain {
            ArmChain::Six(chain) => Prepared::Six(chain.prepared()),
            ArmChain::Seven(chain) => Prepared::Seven(chain.prepared()),
        };
        Self { spec, chain }
    }

    fn write(&self, q_deg: &[f64], out: &mut impl Write) -> Result<()> {
        let dof = self.spec.dof();
        if q_deg.len() != dof {
            return Err(usage_error!(
                "arm '{}' has {dof} joints, got {} angles",
                self.spec.name,
                q_deg.len()
            ));
        }
        if let Some(i) = q_deg.iter().position(|v| !v.is_finite()) {
            return Err(usage_error!("angle {} is not finite", i + 1));
        }
        let output = match &self.chain {
            Prepared::Six(chain) => self.evaluate(chain, q_deg),
            Prepared::Seven(chain) => self.evaluate(chain, q_deg),
        };
        serde_json::to_writer(&mut *out, &output).context("writing JSON")?;
        out.write_all(b"\n").context("writing JSON")?;
        Ok(())
    }

    fn evaluate<'q, const N: usize>(
        &'q self,
        chain: &PreparedChain<N>,
        q_deg: &'q [f64],
    ) -> FkOutput<'q>
    where
        SMatrix<f64, 6, N>: SingularValues6,
    {
        let q = SVector::<f64, N>::from_iterator(q_deg.iter().map(|v| v.to_radians()));
        let scale = self.spec.length_scale;
        let fkj = chain.fk_and_jacobian(&q);
        // Linear rows to the file's length unit per radian.
        let mut j0 = fkj.jacobian;
        for mut row in j0.fixed_rows_mut::<3>(0).row_iter_mut() {
            row *= scale;
        }
        let cond = condition_number(&j0);
        let mut t = [[0.0, 0.0, 0.0, 1.0]; 4];
        for (r, row) in t.iter_mut().take(3).enumerate() {
            for (c, value) in row.iter_mut().take(3).enumerate() {
                *value = fkj.rotation[(r, c)];
            }
            row[3] = fkj.position[r] * scale;
        }
        let euler = euler_zyx_from_matrix(&fkj.rotation);
        FkOutput {
            arm: &self.spec.name,
            q_deg,
            t,
            j0: j0
                .row_iter()
                .map(|row| row.iter().copied().collect())
                .collect(),
            euler_zyx_deg: [
                euler[0].to_degrees(),
                euler[1].to_degrees(),
                euler[2].to_degrees(),
            ],
            cond: cond.is_finite().then_some(cond),
            manipulability: manipulability(&j0),
            within_limits: chain.chain.within_limits(&q),
        }
    }
}

fn run_fk(args: FkArgs) -> Result<()> {
    let spec = load_arm(&args.arm)?;
    let evaluator = FkEvaluator::new(&spec);
    let stdout = std::io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    if args.jsonl {
        run_jsonl(&evaluator, &mut out)?;
    } else {
        let q_deg = parse_degrees(&args.deg, "--deg")?;
        evaluator.write(&q_deg, &mut out)?;
    }
    out.flush().context("writing to stdout")?;
    Ok(())
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonlInput {
    q_deg: Vec<f64>,
}

/// serde_json appends " at line L column C" (of the one-line document); the
/// column is kept, the line is the stdin line number instead.
fn json_error_text(error: &serde_json::Error) -> String {
    let text = error.to_string();
    let suffix = format!(" at line {} column {}", error.line(), error.column());
    let message = text.strip_suffix(&suffix).unwrap_or(&text);
    format!("column {}: {message}", error.column())
}

fn run_jsonl(evaluator: &FkEvaluator<'_>, out: &mut impl Write) -> Result<()> {
    let stdin = std::io::stdin();
    let mut line = String::new();
    let mut reader = stdin.lock();
    let mut number = 0usize;
    loop {
        line.clear();
        let read = reader.read_line(&mut line).context("reading stdin")?;
        if read == 0 {
            return Ok(());
        }
        number += 1;
        if line.trim().is_empty() {
            continue;
        }
        let input: JsonlInput = serde_json::from_str(line.trim_end())
            .map_err(|e| usage_error!("stdin line {number}: {}", json_error_text(&e)))?;
        evaluator
            .write(&input.q_deg, out)
            .with_context(|| format!("stdin line {number}"))?;
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseInput {
    #[serde(rename = "T")]
    t: Option<[[f64; 4]; 4]>,
    position: Option<[f64; 3]>,
    euler_zyx_deg: Option<[f64; 3]>,
}

/// Largest deviation of the rotation block from orthonormal that is taken
/// for rounding of a printed matrix rather than a wrong input.
const ORTHONORMAL_TOLERANCE: f64 = 1e-6;

/// The target ⁰_Wrist T in SI from the pose JSON (lengths in file units).
fn parse_pose(text: &str, origin: &str, length_scale: f64) -> Result<Isometry3<f64>> {
    let input: PoseInput =
        serde_json::from_str(text).map_err(|e| usage_error!("{origin}: invalid pose JSON: {e}"))?;
    let all_finite = |values: &[f64]| values.iter().all(|v| v.is_finite());
    match (input.t, input.position, input.euler_zyx_deg) {
        (Some(t), None, None) => {
            if !t.iter().all(|row| all_finite(row)) {
                return Err(usage_error!("{origin}: T has a non-finite element"));
            }
            let bottom = t[3];
            if (bottom[0].abs() + bottom[1].abs() + bottom[2].abs() + (bottom[3] - 1.0).abs())
                > 1e-9
            {
                return Err(usage_error!(
                    "{origin}: T row 4 must be [0, 0, 0, 1], got {bottom:?}"
                ));
            }
            let m = Matrix3::from_fn(|r, c| t[r][c]);
            let deviation = (m.transpose() * m - Matrix3::identity()).amax();
            if deviation > ORTHONORMAL_TOLERANCE || m.determinant() <= 0.0 {
                return Err(usage_error!(
                    "{origin}: T's 3×3 block is not a rotation (|RᵀR − I| = {deviation:e}, det = {})",
                    m.determinant()
                ));
            }
            let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&m));
            let translation = Translation3::new(t[0][3], t[1][3], t[2][3]).vector / length_scale;
            Ok(Isometry3::from_parts(translation.into(), rotation))
        }
        (None, Some(position), Some(euler)) => {
            if !all_finite(&position) || !all_finite(&euler) {
                return Err(usage_error!("{origin}: pose has a non-finite value"));
            }
            let gba = Vector3::new(
                euler[0].to_radians(),
                euler[1].to_radians(),
                euler[2].to_radians(),
            );
            let rotation = UnitQuaternion::from_rotation_matrix(&rotation_from_euler_zyx(&gba));
            let translation = Vector3::from(position) / length_scale;
            Ok(Isometry3::from_parts(translation.into(), rotation))
        }
        _ => Err(usage_error!(
            "{origin}: pose JSON needs either \"T\" or both \"position\" and \"euler_zyx_deg\""
        )),
    }
}

#[derive(Serialize)]
struct IkSolutionOutput {
    q_deg: [f64; 6],
    shoulder: &'static str,
    elbow: &'static str,
    wrist: &'static str,
    /// Euclidean joint-space distance to the current configuration (deg).
    distance_deg: f64,
    /// θ5 ≈ 0: only θ4 ± θ6 is determined, θ4 kept at --current-deg.
    wrist_singular: bool,
}

#[derive(Serialize)]
struct IkOutput<'a> {
    arm: &'a str,
    reachability: &'static str,
    /// True when the pose is inside the workspace (even if out of limits).
    in_workspace: bool,
    current_deg: [f64; 6],
    wrist_singular: bool,
    shoulder_singular: bool,
    rejected_by_limits: usize,
    solutions: Vec<IkSolutionOutput>,
}

fn reachability_name(reachability: Reachability) -> &'static str {
    match reachability {
        Reachability::Reachable => "reachable",
        Reachability::OutOfLimits => "out_of_limits",
        Reachability::InsideShoulderOffset => "inside_shoulder_offset",
        Reachability::OutsideElbowRange => "outside_elbow_range",
    }
}

fn degrees6(q: &MerlinJoints) -> [f64; 6] {
    let mut out = [0.0; 6];
    for (o, v) in out.iter_mut().zip(q.iter()) {
        *o = v.to_degrees();
    }
    out
}

fn ik_output<'a>(spec: &'a ArmSpec, current_deg: [f64; 6], result: &IkSolutions) -> IkOutput<'a> {
    IkOutput {
        arm: &spec.name,
        reachability: reachability_name(result.reachability),
        in_workspace: result.reachability.in_workspace(),
        current_deg,
        wrist_singular: result.wrist_singular,
        shoulder_singular: result.shoulder_singular,
        rejected_by_limits: result.rejected_by_limits,
        solutions: result
            .solutions()
            .iter()
            .map(|s| IkSolutionOutput {
                q_deg: degrees6(&s.q),
                shoulder: match s.branch.shoulder {
                    Shoulder::Left => "left",
                    Shoulder::Right => "right",
                },
                elbow: match s.branch.elbow {
                    Elbow::Up => "up",
                    Elbow::Down => "down",
                },
                wrist: match s.branch.wrist {
                    Wrist::NoFlip => "no_flip",
                    Wrist::Flip => "flip",
                },
                distance_deg: s.distance.to_degrees(),
                wrist_singular: s.wrist_singular,
            })
            .collect(),
    }
}

fn run_ik(args: IkArgs) -> Result<()> {
    let spec = load_arm(&args.arm)?;
    let chain = spec.chain.as_six().ok_or_else(|| {
        usage_error!(
            "arm '{}' has {} joints; inverse pose needs the 6-joint Merlin structure",
            spec.name,
            spec.dof()
        )
    })?;
    let ik = MerlinIk::new(*chain).map_err(|e| usage_error!("arm '{}': {e}", spec.name))?;

    let mut current_deg = [0.0; 6];
    if let Some(values) = &args.current_deg {
        let degrees = parse_degrees(values, "--current-deg")?;
        if degrees.len() != 6 {
            return Err(usage_error!(
                "--current-deg needs 6 angles, got {}",
                degrees.len()
            ));
        }
        current_deg.copy_from_slice(&degrees);
    }
    let current = MerlinJoints::from_iterator(current_deg.iter().map(|v| v.to_radians()));

    let (text, origin) = if args.pose_json == "-" {
        let mut text = String::new();
        std::io::stdin()
            .read_to_string(&mut text)
            .map_err(|e| usage_error!("reading pose JSON from stdin: {e}"))?;
        (text, "stdin".to_string())
    } else {
        let text = std::fs::read_to_string(&args.pose_json)
            .map_err(|e| usage_error!("cannot read pose JSON {}: {e}", args.pose_json))?;
        (text, args.pose_json.clone())
    };
    let target = parse_pose(&text, &origin, spec.length_scale)?;
    let result = ik
        .solve(&target, &current)
        .map_err(|e| usage_error!("{e}"))?;

    let stdout = std::io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    serde_json::to_writer(&mut out, &ik_output(&spec, current_deg, &result))
        .context("writing JSON")?;
    out.write_all(b"\n").context("writing to stdout")?;
    out.flush().context("writing to stdout")?;
    Ok(())
}
