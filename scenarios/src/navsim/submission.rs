//! navsim's submission pickle (`run_create_submission_pickle.py`): reading it, and writing one navsim reads.
//!
//! # Scheme
//!
//! The file is a pickle of `{"team_name", "authors", "email", "institution", "country / region", "predictions":
//! [{token: Trajectory}, ...]}`; each `navsim.common.dataclasses.Trajectory` holds `poses`, a numpy (N, 3) array
//! in the ego rear-axle frame (float32 or float64, kept), and a nuPlan `TrajectorySampling`. Writing produces the
//! same classes with protocol 4 — `NEWOBJ` + `BUILD` of navsim's dataclasses, numpy's own
//! `_reconstruct`/`BUILD` array layout with float32 poses — so `pickle.load` in a navsim environment gives the
//! objects `run_pdm_score_from_submission.py` expects.

use std::path::Path;

use super::metric_cache::{read_bounded, CacheError};
use super::pickle::{self, Value};
use super::tree::{attr, dict_get, dict_items, err, expect_class, items, ndarray, number, string, Dtype};

/// Largest submission file read, bytes (navtest's 12k tokens at float64 are ~2 MB).
pub const MAX_SUBMISSION_BYTES: u64 = 1 << 30;

/// One submitted trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct NavsimTrajectory {
    /// `[x, y, heading]` per pose, ego rear-axle frame at t = 0 (float32 values widened exactly).
    pub poses: Vec<[f64; 3]>,
    /// Whether the array was float32.
    pub float32: bool,
    /// `trajectory_sampling.interval_length`, s.
    pub interval_length_s: f64,
}

/// A submission pickle's content.
#[derive(Clone, Debug, PartialEq)]
pub struct NavsimSubmission {
    pub team_name: String,
    /// Token → trajectory, or why that entry cannot be used (a bad array: only that token's row is invalid).
    pub predictions: Vec<(String, Result<NavsimTrajectory, String>)>,
}

/// Whether bytes look like a pickle (protocol 2+ starts with `PROTO`).
pub fn looks_like_pickle(bytes: &[u8]) -> bool {
    bytes.first() == Some(&0x80)
}

/// Reads a submission pickle file.
pub fn read_submission(path: &Path) -> Result<NavsimSubmission, CacheError> {
    let p = path.display().to_string();
    let bytes = read_bounded(path, MAX_SUBMISSION_BYTES)?;
    parse_submission(&bytes).map_err(|detail| CacheError::Content { path: p, detail })
}

fn trajectory(v: &Value, path: &str) -> Result<NavsimTrajectory, String> {
    expect_class(v, path, "Trajectory")?;
    let poses = ndarray(&attr(v, path, "poses")?, &format!("{path}.poses"))?;
    if poses.shape.len() != 2 || poses.shape[1] != 3 {
        return err(&format!("{path}.poses"), format!("shape {:?}, expected (N, 3)", poses.shape));
    }
    let float32 = match poses.dtype {
        Dtype::F4 => true,
        Dtype::F8 => false,
        other => return err(&format!("{path}.poses"), format!("dtype {}, expected float32 or float64", other.name())),
    };
    if let Some(x) = poses.data.iter().find(|x| !x.is_finite()) {
        return err(&format!("{path}.poses"), format!("must be finite, found {x}"));
    }
    let sp = format!("{path}.trajectory_sampling");
    let sampling = attr(v, path, "trajectory_sampling")?;
    expect_class(&sampling, &sp, "TrajectorySampling")?;
    let interval_length_s = number(&attr(&sampling, &sp, "interval_length")?, &format!("{sp}.interval_length"))?;
    let num_poses = number(&attr(&sampling, &sp, "num_poses")?, &format!("{sp}.num_poses"))?;
    if num_poses as usize != poses.shape[0] {
        return err(&sp, format!("num_poses {num_poses} but poses has {} rows", poses.shape[0]));
    }
    let poses = poses.data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    Ok(NavsimTrajectory { poses, float32, interval_length_s })
}

/// Parses the bytes of a submission pickle.
pub fn parse_submission(bytes: &[u8]) -> Result<NavsimSubmission, String> {
    let root = pickle::load(bytes).map_err(|e| e.to_string())?;
    let team_name = match dict_get(&root, "team_name") {
        Some(v) => string(&v, "team_name")?.to_string(),
        None if matches!(root, Value::Dict(_)) => "submission".to_string(),
        None => return err("submission", format!("expected a dict, found {}", root.kind())),
    };
    let preds = dict_get(&root, "predictions").ok_or_else(|| "predictions: missing".to_string())?;
    let mut predictions = Vec::new();
    for (i, d) in items(&preds, "predictions")?.iter().enumerate() {
        for (k, t) in dict_items(d, &format!("predictions[{i}]"))? {
            let token = string(&k, &format!("predictions[{i}]"))?.to_string();
            let path = format!("predictions[{i}][{token:?}]");
            predictions.push((token, trajectory(&t, &path)));
        }
    }
    Ok(NavsimSubmission { team_name, predictions })
}

/// Writes pickle opcodes (protocol 4, no framing: valid for every reader of protocol ≥ 4).
struct Writer {
    out: Vec<u8>,
}

impl Writer {
    fn str(&mut self, s: &str) {
        let b = s.as_bytes();
        if b.len() < 256 {
            self.out.push(0x8c);
            self.out.push(b.len() as u8);
        } else {
            self.out.push(b'X');
            self.out.extend((b.len() as u32).to_le_bytes());
        }
        self.out.extend(b);
    }
    fn global(&mut self, module: &str, name: &str) {
        self.str(module);
        self.str(name);
        self.out.push(0x93); // STACK_GLOBAL
    }
    fn float(&mut self, x: f64) {
        self.out.push(b'G');
        self.out.extend(x.to_be_bytes());
    }
    fn int(&mut self, i: u32) {
        self.out.push(b'J');
        self.out.extend((i as i32).to_le_bytes());
    }
    fn bytes(&mut self, b: &[u8]) {
        self.out.push(b'B');
        self.out.extend((b.len() as u32).to_le_bytes());
        self.out.extend(b);
    }
    /// `numpy.dtype('f4', False, True)` with its `BUILD` state.
    fn dtype_f4(&mut self) {
        self.global("numpy", "dtype");
        self.str("f4");
        self.out.push(0x89); // False
        self.out.push(0x88); // True
        self.out.push(0x87); // TUPLE3
        self.out.push(b'R');
        self.out.push(b'(');
        self.int(3);
        self.str("<");
        self.out.extend([b'N', b'N', b'N']);
        self.out.push(b'J');
        self.out.extend((-1i32).to_le_bytes());
        self.out.push(b'J');
        self.out.extend((-1i32).to_le_bytes());
        self.int(0);
        self.out.push(b't');
        self.out.push(b'b');
    }
    /// A float32 (N, 3) array as numpy's `ndarray.__reduce__` writes it.
    fn poses_f32(&mut self, poses: &[[f64; 3]]) {
        self.global("numpy.core.multiarray", "_reconstruct");
        self.global("numpy", "ndarray");
        self.int(0);
        self.out.push(0x85); // (0,)
        self.out.push(b'C');
        self.out.push(1);
        self.out.push(b'b');
        self.out.push(0x87); // (ndarray, (0,), b'b')
        self.out.push(b'R');
        self.out.push(b'(');
        self.int(1);
        self.int(poses.len() as u32);
        self.int(3);
        self.out.push(0x86); // shape
        self.dtype_f4();
        self.out.push(0x89); // not Fortran
        let raw: Vec<u8> = poses.iter().flat_map(|p| p.iter().flat_map(|&x| (x as f32).to_le_bytes())).collect();
        self.bytes(&raw);
        self.out.push(b't');
        self.out.push(b'b');
    }
    /// `cls.__new__(cls)` then `BUILD` with a dict state (the caller writes the dict's items between the marks).
    fn new_object(&mut self, module: &str, name: &str) {
        self.global(module, name);
        self.out.push(b')');
        self.out.push(0x81); // NEWOBJ
        self.out.push(b'}');
        self.out.push(b'(');
    }
    fn end_object(&mut self) {
        self.out.push(b'u'); // SETITEMS
        self.out.push(b'b'); // BUILD
    }
}

/// The bytes of a navsim submission pickle: `trajectories` are `(token, poses)` with poses in the ego rear-axle
/// frame at 0.5 s (written as float32, as navsim agents emit them).
///
/// # Examples
///
/// ```
/// use scenarios::navsim::submission::{parse_submission, write_submission};
/// let poses = vec![[1.0, 0.0, 0.0]; 8];
/// let bytes = write_submission("team", &[("tok".to_string(), poses.clone())], 0.5);
/// let back = parse_submission(&bytes).unwrap();
/// assert_eq!(back.team_name, "team");
/// let t = back.predictions[0].1.as_ref().unwrap();
/// assert!(t.float32);
/// assert_eq!(t.poses, poses);
/// ```
pub fn write_submission(team_name: &str, trajectories: &[(String, Vec<[f64; 3]>)], interval_length_s: f64) -> Vec<u8> {
    let mut w = Writer { out: vec![0x80, 4] };
    w.out.push(b'}');
    w.out.push(b'(');
    for key in ["team_name", "email", "institution", "country / region"] {
        w.str(key);
        w.str(team_name);
    }
    w.str("authors");
    w.out.push(b']');
    w.out.push(b'(');
    w.str(team_name);
    w.out.push(b'e');
    w.str("predictions");
    w.out.push(b']');
    w.out.push(b'}');
    w.out.push(b'(');
    for (token, poses) in trajectories {
        w.str(token);
        w.new_object("navsim.common.dataclasses", "Trajectory");
        w.str("poses");
        w.poses_f32(poses);
        w.str("trajectory_sampling");
        w.new_object("nuplan.planning.simulation.trajectory.trajectory_sampling", "TrajectorySampling");
        w.str("num_poses");
        w.int(poses.len() as u32);
        w.str("time_horizon");
        w.float(poses.len() as f64 * interval_length_s);
        w.str("interval_length");
        w.float(interval_length_s);
        w.end_object();
        w.end_object();
    }
    w.out.push(b'u'); // the predictions dict's items
    w.out.push(b'a'); // appended to the list
    w.out.push(b'u'); // the root dict's items
    w.out.push(b'.');
    w.out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_pickles_read_back_and_bad_arrays_only_spoil_their_token() {
        let a = vec![[1.0, 2.0, 0.1]; 8];
        let b = vec![[0.5, -1.0, 0.0]; 8];
        let bytes = write_submission("t", &[("a".into(), a.clone()), ("b".into(), b)], 0.5);
        let s = parse_submission(&bytes).unwrap();
        assert_eq!(s.predictions.len(), 2);
        let got = s.predictions[0].1.as_ref().unwrap();
        assert_eq!(got.poses[0][2], 0.1f32 as f64);
        assert_eq!(got.interval_length_s, 0.5);
        // 7 poses but num_poses 8: patch the first token's row count in the shape (int 8 → 7 right after "a").
        let mut bad = bytes.clone();
        let shape_at = bad.windows(10).position(|w| w == [b'J', 1, 0, 0, 0, b'J', 8, 0, 0, 0]).unwrap();
        bad[shape_at + 6] = 7;
        let s = parse_submission(&bad).unwrap();
        assert!(s.predictions[0].1.as_ref().unwrap_err().contains("predictions[0][\"a\"]"));
        assert!(s.predictions[1].1.is_ok());
    }
}
