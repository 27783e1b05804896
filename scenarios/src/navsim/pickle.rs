//! A pickle reader that never runs anything: the opcodes of protocols 0–5 are interpreted into a tree of
//! [`Value`]s.
//!
//! # Scheme
//!
//! Python's unpickler calls whatever a pickle names (`GLOBAL`/`STACK_GLOBAL` import a callable, `REDUCE` calls it,
//! `BUILD` calls `__setstate__`). Here a class reference is only a name ([`Value::Global`]); `REDUCE` and `NEWOBJ`
//! make an [`Object`] recording the class path, the arguments and how it was built, and `BUILD` stores the state on
//! it. The names are checked against an allow list **when they are read**: a pickle that names anything else
//! (`os.system`, `builtins.eval`, …) is refused with an error naming the class, and nothing is ever called or
//! imported. Later stages (`metric_cache`, `submission`) turn the tree into s2sim types.
//!
//! Containers are shared (`Rc`) because the memo lets a pickle refer to one object several times, and mutable
//! (`RefCell`) because `APPEND`/`SETITEM`/`BUILD` fill them after they are memoised. Every opcode creates at most
//! a constant number of values, so memory is linear in the input size; the reader does no recursion.

use std::cell::RefCell;
use std::collections::HashMap;
use std::rc::Rc;

/// A class a pickle may name: `(module, name)`.
pub type ClassPath = (String, String);

/// How an [`Object`] was built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Built {
    /// `REDUCE`: the class path called with positional arguments.
    Reduce,
    /// `NEWOBJ`/`NEWOBJ_EX`: `cls.__new__(cls, *args)`, then usually `BUILD`.
    NewObj,
}

/// A recorded object: what Python would have built, without building it.
#[derive(Debug)]
pub struct Object {
    /// `(module, name)`, shared by every object of the class.
    pub class: Rc<ClassPath>,
    pub built: Built,
    pub args: Vec<Value>,
    /// The `BUILD` state, if any.
    pub state: Option<Value>,
}

impl Object {
    /// `module.name`.
    pub fn path(&self) -> String {
        format!("{}.{}", self.class.0, self.class.1)
    }

    /// The class name (last part of the path).
    pub fn name(&self) -> &str {
        &self.class.1
    }
}

/// One node of the tree.
#[derive(Clone, Debug)]
pub enum Value {
    None,
    Bool(bool),
    Int(i64),
    /// An integer that does not fit in i64 (little-endian two's complement bytes).
    BigInt(Rc<Vec<u8>>),
    Float(f64),
    Str(Rc<str>),
    Bytes(Rc<[u8]>),
    List(Rc<RefCell<Vec<Value>>>),
    Tuple(Rc<[Value]>),
    Dict(Rc<RefCell<Vec<(Value, Value)>>>),
    Set(Rc<RefCell<Vec<Value>>>),
    /// A class or function reference (only allowed names exist).
    Global(Rc<ClassPath>),
    Object(Rc<RefCell<Object>>),
}

impl Value {
    /// A short name of the value's kind, for error messages.
    pub fn kind(&self) -> String {
        match self {
            Value::None => "None".into(),
            Value::Bool(_) => "bool".into(),
            Value::Int(_) | Value::BigInt(_) => "int".into(),
            Value::Float(_) => "float".into(),
            Value::Str(_) => "str".into(),
            Value::Bytes(_) => "bytes".into(),
            Value::List(_) => "list".into(),
            Value::Tuple(_) => "tuple".into(),
            Value::Dict(_) => "dict".into(),
            Value::Set(_) => "set".into(),
            Value::Global(g) => format!("class {}.{}", g.0, g.1),
            Value::Object(o) => o.borrow().path(),
        }
    }
}

/// Why a pickle could not be read.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PickleError {
    #[error("truncated pickle: {0} at byte {1}")]
    Truncated(&'static str, usize),
    #[error("pickle refers to {0}, which s2sim does not read (nothing was run)")]
    ForeignClass(String),
    #[error("unsupported pickle opcode 0x{0:02x} at byte {1}")]
    Opcode(u8, usize),
    #[error("malformed pickle at byte {1}: {0}")]
    Malformed(String, usize),
    #[error("pickle too large: {0}")]
    TooLarge(String),
}

/// The classes and functions a pickle may name (navsim's metric cache and submission, nuPlan's state classes,
/// numpy's reducers, shapely's WKB loader, pathlib).
pub fn is_allowed_class(module: &str, name: &str) -> bool {
    const ALLOWED: &[(&str, &str)] = &[
        ("navsim.planning.metric_caching.metric_cache", "MetricCache"),
        ("navsim.planning.simulation.planner.pdm_planner.observation.pdm_observation", "PDMObservation"),
        ("navsim.planning.simulation.planner.pdm_planner.observation.pdm_occupancy_map", "PDMOccupancyMap"),
        ("navsim.planning.simulation.planner.pdm_planner.observation.pdm_occupancy_map", "PDMDrivableMap"),
        ("navsim.planning.simulation.planner.pdm_planner.utils.pdm_path", "PDMPath"),
        ("navsim.common.dataclasses", "Trajectory"),
        ("nuplan.common.actor_state.ego_state", "EgoState"),
        ("nuplan.common.actor_state.car_footprint", "CarFootprint"),
        ("nuplan.common.actor_state.vehicle_parameters", "VehicleParameters"),
        ("nuplan.common.actor_state.dynamic_car_state", "DynamicCarState"),
        ("nuplan.common.actor_state.state_representation", "StateSE2"),
        ("nuplan.common.actor_state.state_representation", "StateVector2D"),
        ("nuplan.common.actor_state.state_representation", "TimePoint"),
        ("nuplan.planning.simulation.trajectory.interpolated_trajectory", "InterpolatedTrajectory"),
        ("nuplan.planning.simulation.trajectory.trajectory_sampling", "TrajectorySampling"),
        ("nuplan.common.actor_state.agent", "Agent"),
        ("nuplan.common.actor_state.static_object", "StaticObject"),
        ("nuplan.common.actor_state.oriented_box", "OrientedBox"),
        ("nuplan.common.actor_state.scene_object", "SceneObjectMetadata"),
        ("nuplan.common.actor_state.tracked_objects_types", "TrackedObjectType"),
        ("nuplan.common.maps.maps_datatypes", "SemanticMapLayer"),
        ("numpy", "dtype"),
        ("numpy", "ndarray"),
        ("numpy.core.multiarray", "scalar"),
        ("numpy.core.multiarray", "_reconstruct"),
        ("numpy.core.numeric", "_frombuffer"),
        ("numpy._core.multiarray", "scalar"),
        ("numpy._core.multiarray", "_reconstruct"),
        ("numpy._core.numeric", "_frombuffer"),
        ("shapely.io", "from_wkb"),
        ("shapely.wkb", "loads"),
        ("pathlib", "PosixPath"),
        ("pathlib", "PurePosixPath"),
        ("pathlib", "WindowsPath"),
        ("pathlib", "PureWindowsPath"),
        ("pathlib", "Path"),
    ];
    ALLOWED.iter().any(|(m, n)| *m == module && *n == name)
}

/// Upper bound on the memo size and on the stack depth, against hostile pickles (a real metric cache uses ~7k).
const MAX_ITEMS: usize = 50_000_000;

/// The memo: dense for the sequential indices `MEMOIZE` and `BINPUT` use, sparse beyond.
#[derive(Default)]
struct Memo {
    dense: Vec<Option<Value>>,
    sparse: HashMap<usize, Value>,
}

impl Memo {
    const DENSE_MAX: usize = 1 << 22;

    fn get(&self, i: usize) -> Option<Value> {
        match self.dense.get(i) {
            Some(v) => v.clone(),
            None => self.sparse.get(&i).cloned(),
        }
    }

    fn insert(&mut self, i: usize, v: Value) -> Result<(), PickleError> {
        if self.dense.len() + self.sparse.len() >= MAX_ITEMS {
            return Err(PickleError::TooLarge("memo".into()));
        }
        if i < Self::DENSE_MAX && i <= self.dense.len() + 1024 {
            if i >= self.dense.len() {
                self.dense.resize(i + 1, None);
            }
            self.dense[i] = Some(v);
        } else {
            self.sparse.insert(i, v);
        }
        Ok(())
    }
}

enum Slot {
    Mark,
    V(Value),
}

struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], PickleError> {
        if n > self.data.len() - self.pos {
            return Err(PickleError::Truncated(what, self.pos));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    fn u8(&mut self, what: &'static str) -> Result<u8, PickleError> {
        Ok(self.take(1, what)?[0])
    }
    fn u16(&mut self, what: &'static str) -> Result<usize, PickleError> {
        let b = self.take(2, what)?;
        Ok(u16::from_le_bytes([b[0], b[1]]) as usize)
    }
    fn u32(&mut self, what: &'static str) -> Result<usize, PickleError> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    }
    fn i32(&mut self, what: &'static str) -> Result<i32, PickleError> {
        let b = self.take(4, what)?;
        Ok(i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self, what: &'static str) -> Result<usize, PickleError> {
        let b = self.take(8, what)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        usize::try_from(u64::from_le_bytes(a)).map_err(|_| PickleError::TooLarge("length field".into()))
    }
    fn line(&mut self, what: &'static str) -> Result<&'a [u8], PickleError> {
        let rest = &self.data[self.pos..];
        let n = rest.iter().position(|&b| b == b'\n').ok_or(PickleError::Truncated(what, self.pos))?;
        self.pos += n + 1;
        Ok(&rest[..n])
    }
}

fn utf8(b: &[u8], at: usize) -> Result<Rc<str>, PickleError> {
    std::str::from_utf8(b).map(Rc::from).map_err(|_| PickleError::Malformed("string is not UTF-8".into(), at))
}

/// Little-endian two's complement → i64, or the bytes when it does not fit.
fn long_from_bytes(b: &[u8]) -> Value {
    if b.is_empty() {
        return Value::Int(0);
    }
    if b.len() <= 8 {
        let neg = b[b.len() - 1] & 0x80 != 0;
        let mut a = [if neg { 0xff } else { 0 }; 8];
        a[..b.len()].copy_from_slice(b);
        return Value::Int(i64::from_le_bytes(a));
    }
    Value::BigInt(Rc::new(b.to_vec()))
}

fn global(module: &str, name: &str) -> Result<Value, PickleError> {
    if !is_allowed_class(module, name) {
        return Err(PickleError::ForeignClass(format!("{module}.{name}")));
    }
    Ok(Value::Global(Rc::new((module.to_string(), name.to_string()))))
}

/// Reads a whole pickle (its first `STOP`) into a tree. Nothing named in it is imported or called.
///
/// # Examples
///
/// ```
/// use scenarios::navsim::pickle::{load, Value};
/// // pickle.dumps([1, 2.5, "a"], protocol=2)
/// let bytes = b"\x80\x02]q\x00(K\x01G@\x04\x00\x00\x00\x00\x00\x00X\x01\x00\x00\x00aq\x01e.";
/// let Value::List(items) = load(bytes).unwrap() else { panic!() };
/// assert_eq!(items.borrow().len(), 3);
/// // a pickle that would call os.system is refused by name, and nothing runs
/// let evil = b"\x80\x02cos\nsystem\nq\x00X\x04\x00\x00\x00trueq\x01\x85q\x02Rq\x03.";
/// assert!(load(evil).unwrap_err().to_string().contains("os.system"));
/// ```
pub fn load(data: &[u8]) -> Result<Value, PickleError> {
    let mut r = Reader { data, pos: 0 };
    let mut stack: Vec<Slot> = Vec::with_capacity(64);
    // A memo entry takes ≥ 2 bytes of pickle (opcode + its object): reserve for about what the input can hold.
    let mut memo = Memo { dense: Vec::with_capacity((data.len() / 12).min(1 << 20)), sparse: HashMap::new() };
    let mut next_memo = 0usize;

    macro_rules! pop {
        ($at:expr) => {
            match stack.pop() {
                Some(Slot::V(v)) => v,
                Some(Slot::Mark) => return Err(PickleError::Malformed("unexpected mark".into(), $at)),
                None => return Err(PickleError::Malformed("stack underflow".into(), $at)),
            }
        };
    }
    macro_rules! top {
        ($at:expr) => {
            match stack.last() {
                Some(Slot::V(v)) => v.clone(),
                _ => return Err(PickleError::Malformed("stack underflow".into(), $at)),
            }
        };
    }
    macro_rules! push {
        ($v:expr) => {{
            if stack.len() >= MAX_ITEMS {
                return Err(PickleError::TooLarge("stack".into()));
            }
            stack.push(Slot::V($v));
        }};
    }
    // Pops everything down to the topmost mark (removing it).
    macro_rules! pop_mark {
        ($at:expr) => {{
            let Some(m) = stack.iter().rposition(|s| matches!(s, Slot::Mark)) else {
                return Err(PickleError::Malformed("no mark on the stack".into(), $at));
            };
            let items: Vec<Value> = stack
                .drain(m + 1..)
                .map(|s| match s {
                    Slot::V(v) => v,
                    Slot::Mark => Value::None, // unreachable: m is the topmost mark
                })
                .collect();
            stack.pop();
            items
        }};
    }

    loop {
        let at = r.pos;
        let op = r.u8("opcode")?;
        match op {
            0x80 => {
                // PROTO
                let p = r.u8("protocol")?;
                if p > 5 {
                    return Err(PickleError::Malformed(format!("protocol {p}"), at));
                }
            }
            0x95 => {
                // FRAME: a length hint only
                r.take(8, "frame length")?;
            }
            b'.' => {
                // STOP
                return Ok(pop!(at));
            }
            b'(' => stack.push(Slot::Mark),
            b'0' => {
                pop!(at);
            }
            b'1' => {
                pop_mark!(at);
            }
            b'2' => {
                let v = top!(at);
                push!(v)
            }
            b'N' => push!(Value::None),
            0x88 => push!(Value::Bool(true)),
            0x89 => push!(Value::Bool(false)),
            b'J' => push!(Value::Int(r.i32("BININT")? as i64)),
            b'K' => push!(Value::Int(r.u8("BININT1")? as i64)),
            b'M' => push!(Value::Int(r.u16("BININT2")? as i64)),
            0x8a => {
                let n = r.u8("LONG1")? as usize;
                let b = r.take(n, "LONG1")?;
                push!(long_from_bytes(b))
            }
            0x8b => {
                let n = r.i32("LONG4")?;
                let n = usize::try_from(n).map_err(|_| PickleError::Malformed("negative length".into(), at))?;
                let b = r.take(n, "LONG4")?;
                push!(long_from_bytes(b))
            }
            b'I' | b'L' => {
                let line = r.line("INT")?;
                let s = std::str::from_utf8(line).map_err(|_| PickleError::Malformed("INT".into(), at))?;
                let s = s.trim_end_matches('L');
                let v = match s {
                    "00" => Value::Bool(false),
                    "01" => Value::Bool(true),
                    _ => Value::Int(s.parse().map_err(|_| PickleError::Malformed(format!("integer {s:?}"), at))?),
                };
                push!(v)
            }
            b'G' => {
                let b = r.take(8, "BINFLOAT")?;
                let mut a = [0u8; 8];
                a.copy_from_slice(b);
                push!(Value::Float(f64::from_be_bytes(a)))
            }
            b'F' => {
                let line = r.line("FLOAT")?;
                let s = std::str::from_utf8(line).map_err(|_| PickleError::Malformed("FLOAT".into(), at))?;
                push!(Value::Float(s.trim().parse().map_err(|_| PickleError::Malformed(format!("float {s:?}"), at))?))
            }
            0x8c => {
                let n = r.u8("SHORT_BINUNICODE")? as usize;
                let s = utf8(r.take(n, "SHORT_BINUNICODE")?, at)?;
                push!(Value::Str(s))
            }
            b'X' => {
                let n = r.u32("BINUNICODE")?;
                let s = utf8(r.take(n, "BINUNICODE")?, at)?;
                push!(Value::Str(s))
            }
            0x8d => {
                let n = r.u64("BINUNICODE8")?;
                let s = utf8(r.take(n, "BINUNICODE8")?, at)?;
                push!(Value::Str(s))
            }
            b'U' => {
                // SHORT_BINSTRING (protocol 1 str, bytes decoded as latin-1 by default)
                let n = r.u8("SHORT_BINSTRING")? as usize;
                let b = r.take(n, "SHORT_BINSTRING")?;
                push!(Value::Str(Rc::from(b.iter().map(|&c| c as char).collect::<String>())))
            }
            b'T' => {
                let n = r.u32("BINSTRING")?;
                let b = r.take(n, "BINSTRING")?;
                push!(Value::Str(Rc::from(b.iter().map(|&c| c as char).collect::<String>())))
            }
            b'C' => {
                let n = r.u8("SHORT_BINBYTES")? as usize;
                push!(Value::Bytes(Rc::from(r.take(n, "SHORT_BINBYTES")?)))
            }
            b'B' => {
                let n = r.u32("BINBYTES")?;
                push!(Value::Bytes(Rc::from(r.take(n, "BINBYTES")?)))
            }
            0x8e => {
                let n = r.u64("BINBYTES8")?;
                push!(Value::Bytes(Rc::from(r.take(n, "BINBYTES8")?)))
            }
            0x96 => {
                let n = r.u64("BYTEARRAY8")?;
                push!(Value::Bytes(Rc::from(r.take(n, "BYTEARRAY8")?)))
            }
            b']' => push!(Value::List(Rc::new(RefCell::new(Vec::new())))),
            b')' => push!(Value::Tuple(Rc::from(Vec::new()))),
            b'}' => push!(Value::Dict(Rc::new(RefCell::new(Vec::new())))),
            0x8f => push!(Value::Set(Rc::new(RefCell::new(Vec::new())))),
            b'l' => {
                let items = pop_mark!(at);
                push!(Value::List(Rc::new(RefCell::new(items))))
            }
            b't' => {
                let items = pop_mark!(at);
                push!(Value::Tuple(Rc::from(items)))
            }
            0x91 => {
                let items = pop_mark!(at);
                push!(Value::Set(Rc::new(RefCell::new(items))))
            }
            0x85 => {
                let a = pop!(at);
                push!(Value::Tuple(Rc::from(vec![a])))
            }
            0x86 => {
                let b = pop!(at);
                let a = pop!(at);
                push!(Value::Tuple(Rc::from(vec![a, b])))
            }
            0x87 => {
                let c = pop!(at);
                let b = pop!(at);
                let a = pop!(at);
                push!(Value::Tuple(Rc::from(vec![a, b, c])))
            }
            b'd' => {
                let items = pop_mark!(at);
                if items.len() % 2 != 0 {
                    return Err(PickleError::Malformed("odd number of dict items".into(), at));
                }
                let mut pairs = Vec::with_capacity(items.len() / 2);
                let mut it = items.into_iter();
                while let (Some(k), Some(v)) = (it.next(), it.next()) {
                    pairs.push((k, v));
                }
                push!(Value::Dict(Rc::new(RefCell::new(pairs))))
            }
            b'a' => {
                let v = pop!(at);
                match top!(at) {
                    Value::List(l) => l.borrow_mut().push(v),
                    other => return Err(PickleError::Malformed(format!("APPEND to {}", other.kind()), at)),
                }
            }
            b'e' => {
                let items = pop_mark!(at);
                match top!(at) {
                    Value::List(l) => l.borrow_mut().extend(items),
                    other => return Err(PickleError::Malformed(format!("APPENDS to {}", other.kind()), at)),
                }
            }
            b's' => {
                let v = pop!(at);
                let k = pop!(at);
                match top!(at) {
                    Value::Dict(d) => d.borrow_mut().push((k, v)),
                    other => return Err(PickleError::Malformed(format!("SETITEM on {}", other.kind()), at)),
                }
            }
            b'u' => {
                let items = pop_mark!(at);
                if items.len() % 2 != 0 {
                    return Err(PickleError::Malformed("odd number of dict items".into(), at));
                }
                match top!(at) {
                    Value::Dict(d) => {
                        let mut d = d.borrow_mut();
                        let mut it = items.into_iter();
                        while let (Some(k), Some(v)) = (it.next(), it.next()) {
                            d.push((k, v));
                        }
                    }
                    other => return Err(PickleError::Malformed(format!("SETITEMS on {}", other.kind()), at)),
                }
            }
            0x90 => {
                let items = pop_mark!(at);
                match top!(at) {
                    Value::Set(s) => s.borrow_mut().extend(items),
                    other => return Err(PickleError::Malformed(format!("ADDITEMS on {}", other.kind()), at)),
                }
            }
            b'g' => {
                let line = r.line("GET")?;
                let i: usize = std::str::from_utf8(line)
                    .ok()
                    .and_then(|s| s.trim().parse().ok())
                    .ok_or_else(|| PickleError::Malformed("GET index".into(), at))?;
                let v = memo.get(i).ok_or_else(|| PickleError::Malformed(format!("memo {i} unset"), at))?;
                push!(v)
            }
            b'h' | b'j' => {
                let i = if op == b'h' { r.u8("BINGET")? as usize } else { r.u32("LONG_BINGET")? };
                let v = memo.get(i).ok_or_else(|| PickleError::Malformed(format!("memo {i} unset"), at))?;
                push!(v)
            }
            b'p' => {
                let line = r.line("PUT")?;
                let i: usize = std::str::from_utf8(line)
                    .ok()
                    .and_then(|s| s.trim().parse().ok())
                    .ok_or_else(|| PickleError::Malformed("PUT index".into(), at))?;
                let v = top!(at);
                memo.insert(i, v)?;
            }
            b'q' | b'r' => {
                let i = if op == b'q' { r.u8("BINPUT")? as usize } else { r.u32("LONG_BINPUT")? };
                let v = top!(at);
                memo.insert(i, v)?;
            }
            0x94 => {
                // MEMOIZE
                let v = top!(at);
                memo.insert(next_memo, v)?;
                next_memo += 1;
            }
            b'c' => {
                let module = utf8(r.line("GLOBAL module")?, at)?;
                let name = utf8(r.line("GLOBAL name")?, at)?;
                push!(global(&module, &name)?)
            }
            0x93 => {
                let name = pop!(at);
                let module = pop!(at);
                match (module, name) {
                    (Value::Str(m), Value::Str(n)) => push!(global(&m, &n)?),
                    _ => return Err(PickleError::Malformed("STACK_GLOBAL needs two strings".into(), at)),
                }
            }
            b'R' => {
                let args = pop!(at);
                let callable = pop!(at);
                let Value::Global(g) = callable else {
                    return Err(PickleError::Malformed(format!("REDUCE on {}", callable.kind()), at));
                };
                let Value::Tuple(args) = args else {
                    return Err(PickleError::Malformed("REDUCE arguments are not a tuple".into(), at));
                };
                push!(Value::Object(Rc::new(RefCell::new(Object {
                    class: g,
                    built: Built::Reduce,
                    args: args.to_vec(),
                    state: None,
                }))))
            }
            0x81 | 0x92 => {
                // NEWOBJ / NEWOBJ_EX (keyword arguments are dropped; none of the allowed classes uses them)
                if op == 0x92 {
                    pop!(at);
                }
                let args = pop!(at);
                let cls = pop!(at);
                let Value::Global(g) = cls else {
                    return Err(PickleError::Malformed(format!("NEWOBJ on {}", cls.kind()), at));
                };
                let Value::Tuple(args) = args else {
                    return Err(PickleError::Malformed("NEWOBJ arguments are not a tuple".into(), at));
                };
                push!(Value::Object(Rc::new(RefCell::new(Object {
                    class: g,
                    built: Built::NewObj,
                    args: args.to_vec(),
                    state: None,
                }))))
            }
            b'b' => {
                let state = pop!(at);
                match top!(at) {
                    Value::Object(o) => {
                        let mut o = o.borrow_mut();
                        if o.state.is_some() {
                            return Err(PickleError::Malformed("BUILD twice on one object".into(), at));
                        }
                        o.state = Some(state);
                    }
                    other => return Err(PickleError::Malformed(format!("BUILD on {}", other.kind()), at)),
                }
            }
            // PERSID, BINPERSID, EXT1/2/4, INST, OBJ, NEXT_BUFFER, READONLY_BUFFER and anything unknown.
            _ => return Err(PickleError::Opcode(op, at)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_protocol_2_containers_and_shared_references() {
        // pickle.dumps({"a": [1, -2, 3.5], "b": (True, None, b"xy")}, protocol=2), by hand
        let mut p = vec![0x80, 2, b'}', b'q', 0, b'('];
        p.extend(b"X\x01\x00\x00\x00a");
        p.extend(b"]q\x01(K\x01J\xfe\xff\xff\xffG@\x0c\x00\x00\x00\x00\x00\x00e");
        p.extend(b"X\x01\x00\x00\x00b");
        p.extend(b"\x88NC\x02xy\x87");
        p.extend(b"u.");
        let Value::Dict(d) = load(&p).unwrap() else { panic!("dict") };
        let d = d.borrow();
        assert_eq!(d.len(), 2);
        let Value::List(l) = &d[0].1 else { panic!("list") };
        let l = l.borrow();
        assert!(matches!(l[1], Value::Int(-2)));
        assert!(matches!(l[2], Value::Float(x) if x == 3.5));
        let Value::Tuple(t) = &d[1].1 else { panic!("tuple") };
        assert!(matches!(&t[2], Value::Bytes(b) if &**b == b"xy"));
    }

    #[test]
    fn foreign_classes_are_refused_by_name_whatever_the_opcode() {
        // GLOBAL
        let e = load(b"\x80\x02cos\nsystem\nX\x02\x00\x00\x00id\x85R.").unwrap_err();
        assert_eq!(e, PickleError::ForeignClass("os.system".into()));
        // STACK_GLOBAL (protocol 4)
        let e = load(b"\x80\x04\x8c\x08builtins\x8c\x04eval\x93X\x01\x00\x00\x001\x85R.").unwrap_err();
        assert_eq!(e, PickleError::ForeignClass("builtins.eval".into()));
    }

    #[test]
    fn truncated_and_malformed_input_are_errors_not_panics() {
        let good = b"\x80\x02]q\x00(K\x01G@\x04\x00\x00\x00\x00\x00\x00X\x01\x00\x00\x00aq\x01e.";
        for n in 0..good.len() {
            assert!(load(&good[..n]).is_err(), "prefix {n}");
        }
        assert!(matches!(load(b"\x80\x02Q."), Err(PickleError::Opcode(b'Q', 2))));
        assert!(load(b"a.").is_err());
        assert!(load(b"h\x05.").is_err());
        assert!(load(b"\x80\x02X\xff\xff\xff\xff").is_err());
    }

    #[test]
    fn long_integers_keep_their_sign() {
        assert!(matches!(long_from_bytes(&[0xff]), Value::Int(-1)));
        assert!(matches!(long_from_bytes(&[0x00, 0x01]), Value::Int(256)));
        assert!(matches!(long_from_bytes(&[0; 9]), Value::BigInt(_)));
    }
}
