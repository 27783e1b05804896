//! Reading typed values out of a pickle tree ([`Value`]): object states and attributes, Python and numpy numbers,
//! numpy arrays, shapely geometries. Every error names the path of the value inside the pickle
//! (`observation._occupancy_maps[3]`).

use std::rc::Rc;

use super::pickle::{Built, Value};
use super::wkb::{self, Geometry};

/// An error at a path inside the pickle.
pub fn err<T>(path: &str, what: impl std::fmt::Display) -> Result<T, String> {
    Err(format!("{path}: {what}"))
}

/// The object's class name (the last part of its path) must be `name`.
pub fn expect_class(v: &Value, path: &str, name: &str) -> Result<(), String> {
    match v {
        Value::Object(o) if o.borrow().name() == name => Ok(()),
        other => err(path, format!("expected {name}, found {}", other.kind())),
    }
}

/// Looks `key` up in a dict value.
pub fn dict_get(v: &Value, key: &str) -> Option<Value> {
    match v {
        Value::Dict(d) => {
            d.borrow().iter().find(|(k, _)| matches!(k, Value::Str(s) if &**s == key)).map(|(_, v)| v.clone())
        }
        _ => None,
    }
}

/// Attribute `key` of an object built with `BUILD`: its `__dict__` state, or the slots dict of a
/// `(dict_or_None, slots)` state.
pub fn attr(v: &Value, path: &str, key: &str) -> Result<Value, String> {
    let Value::Object(o) = v else { return err(path, format!("expected an object, found {}", v.kind())) };
    let o = o.borrow();
    let found = match &o.state {
        Some(s @ Value::Dict(_)) => dict_get(s, key),
        Some(Value::Tuple(t)) if t.len() == 2 => dict_get(&t[1], key).or_else(|| dict_get(&t[0], key)),
        _ => None,
    };
    found.ok_or_else(|| format!("{path}.{key}: missing in the state of {}", o.path()))
}

/// The positional arguments of an object built with `REDUCE` (or `NEWOBJ`).
pub fn args(v: &Value, path: &str, n: usize) -> Result<Vec<Value>, String> {
    let Value::Object(o) = v else { return err(path, format!("expected an object, found {}", v.kind())) };
    let o = o.borrow();
    if o.args.len() < n {
        return err(path, format!("{} has {} arguments, expected {n}", o.path(), o.args.len()));
    }
    Ok(o.args.clone())
}

/// A list or tuple's items.
pub fn items(v: &Value, path: &str) -> Result<Vec<Value>, String> {
    match v {
        Value::List(l) => Ok(l.borrow().clone()),
        Value::Tuple(t) => Ok(t.to_vec()),
        other => err(path, format!("expected a list, found {}", other.kind())),
    }
}

/// A dict's items, in order.
pub fn dict_items(v: &Value, path: &str) -> Result<Vec<(Value, Value)>, String> {
    match v {
        Value::Dict(d) => Ok(d.borrow().clone()),
        other => err(path, format!("expected a dict, found {}", other.kind())),
    }
}

pub fn string(v: &Value, path: &str) -> Result<Rc<str>, String> {
    match v {
        Value::Str(s) => Ok(s.clone()),
        other => err(path, format!("expected a str, found {}", other.kind())),
    }
}

pub fn int(v: &Value, path: &str) -> Result<i64, String> {
    match v {
        Value::Int(i) => Ok(*i),
        Value::Bool(b) => Ok(*b as i64),
        Value::Object(_) => match scalar(v, path)? {
            Scalar::I(i) => Ok(i),
            Scalar::F(_) => err(path, "expected an integer, found a numpy float"),
        },
        other => err(path, format!("expected an int, found {}", other.kind())),
    }
}

/// A number: Python float/int/bool or a numpy scalar. Non-finite values are errors.
pub fn number(v: &Value, path: &str) -> Result<f64, String> {
    let x = match v {
        Value::Float(f) => *f,
        Value::Int(i) => *i as f64,
        Value::Bool(b) => *b as i64 as f64,
        Value::Object(_) => match scalar(v, path)? {
            Scalar::F(f) => f,
            Scalar::I(i) => i as f64,
        },
        other => return err(path, format!("expected a number, found {}", other.kind())),
    };
    if !x.is_finite() {
        return err(path, format!("must be finite, found {x}"));
    }
    Ok(x)
}

/// `attr(v, key)` read as a number; the path of an error is built only when there is one.
pub fn number_field(v: &Value, path: &str, key: &str) -> Result<f64, String> {
    let x = attr(v, path, key)?;
    number(&x, "").map_err(|e| format!("{path}.{key}{e}"))
}

/// A numpy element type this reader decodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    F8,
    F4,
    I8,
    I4,
}

impl Dtype {
    pub fn size(self) -> usize {
        match self {
            Dtype::F8 | Dtype::I8 => 8,
            Dtype::F4 | Dtype::I4 => 4,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Dtype::F8 => "float64",
            Dtype::F4 => "float32",
            Dtype::I8 => "int64",
            Dtype::I4 => "int32",
        }
    }
}

/// A decoded numpy dtype: element type and byte order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NumpyDtype {
    pub dtype: Dtype,
    pub little: bool,
}

/// `numpy.dtype(str, align, copy)` with its `BUILD` state `(version, byteorder, ...)`.
pub fn dtype(v: &Value, path: &str) -> Result<NumpyDtype, String> {
    expect_class(v, path, "dtype")?;
    let Value::Object(obj) = v else { return err(path, "expected a dtype") };
    let code = match obj.borrow().args.first() {
        Some(Value::Str(s)) => s.clone(),
        _ => return err(path, "numpy dtype without its type code"),
    };
    let dtype = match &*code {
        "f8" => Dtype::F8,
        "f4" => Dtype::F4,
        "i8" => Dtype::I8,
        "i4" => Dtype::I4,
        other => return err(path, format!("numpy dtype {other:?} is not read (f8, f4, i8, i4 are)")),
    };
    Ok(NumpyDtype { dtype, little: little_endian(obj, path)? })
}

/// A numpy dtype's byte order, from its state `(version, order, ...)`: little-endian unless it says `>`.
fn little_endian(dtype: &std::cell::RefCell<super::pickle::Object>, path: &str) -> Result<bool, String> {
    match &dtype.borrow().state {
        Some(Value::Tuple(t)) if t.len() >= 2 => match &t[1] {
            Value::Str(s) if &**s == "<" || &**s == "=" || &**s == "|" => Ok(true),
            Value::Str(s) if &**s == ">" => Ok(false),
            other => err(path, format!("numpy byte order {}", other.kind())),
        },
        None => Ok(true),
        _ => err(path, "numpy dtype state is not a tuple"),
    }
}

/// A numpy unicode array (dtype `<U n`: n UTF-32 code units per element, NUL-padded), pickled as
/// [`ndarray`]'s `_reconstruct` form, as its strings in C order.
pub fn unicode_array(v: &Value, path: &str) -> Result<Vec<String>, String> {
    let bad = || format!("{path}: expected a list of str or a numpy unicode array, found {}", v.kind());
    let Value::Object(o) = v else { return Err(bad()) };
    let o = o.borrow();
    let Some(Value::Tuple(s)) = &o.state else { return Err(bad()) };
    if o.name() != "_reconstruct" || s.len() != 5 {
        return Err(bad());
    }
    let count = shape_of(&s[1], &format!("{path}.shape"))?
        .into_iter()
        .try_fold(1usize, |a, n| a.checked_mul(n).ok_or_else(|| format!("{path}: shape overflows")))?;
    let Value::Object(d) = &s[2] else { return Err(bad()) };
    let code = match d.borrow().args.first() {
        Some(Value::Str(c)) => c.to_string(),
        _ => return Err(bad()),
    };
    let little = little_endian(d, &format!("{path}.dtype"))?;
    let width: usize = code
        .strip_prefix('U')
        .and_then(|n| n.parse().ok())
        .ok_or_else(|| format!("{path}: numpy dtype {code:?} is not a unicode string type"))?;
    let Value::Bytes(raw) = &s[4] else { return Err(bad()) };
    if width.checked_mul(4).and_then(|w| w.checked_mul(count)) != Some(raw.len()) {
        return Err(format!("{path}: {count} strings of {width} characters in {} bytes", raw.len()));
    }
    if width == 0 {
        return Ok(vec![String::new(); count]);
    }
    raw.chunks_exact(width * 4)
        .map(|e| {
            e.chunks_exact(4)
                .map(|c| {
                    let c: [u8; 4] = [c[0], c[1], c[2], c[3]];
                    if little {
                        u32::from_le_bytes(c)
                    } else {
                        u32::from_be_bytes(c)
                    }
                })
                .take_while(|&u| u != 0)
                .map(|u| char::from_u32(u).ok_or_else(|| format!("{path}: invalid character {u:#x}")))
                .collect()
        })
        .collect()
}

fn decode(d: NumpyDtype, b: &[u8]) -> Scalar {
    let mut a8 = [0u8; 8];
    let mut a4 = [0u8; 4];
    match d.dtype {
        Dtype::F8 | Dtype::I8 => {
            a8.copy_from_slice(&b[..8]);
            if !d.little {
                a8.reverse();
            }
            if d.dtype == Dtype::F8 {
                Scalar::F(f64::from_le_bytes(a8))
            } else {
                Scalar::I(i64::from_le_bytes(a8))
            }
        }
        Dtype::F4 | Dtype::I4 => {
            a4.copy_from_slice(&b[..4]);
            if !d.little {
                a4.reverse();
            }
            if d.dtype == Dtype::F4 {
                Scalar::F(f32::from_le_bytes(a4) as f64)
            } else {
                Scalar::I(i32::from_le_bytes(a4) as i64)
            }
        }
    }
}

/// A numpy scalar's value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scalar {
    F(f64),
    I(i64),
}

/// `numpy.core.multiarray.scalar(dtype, bytes)`.
pub fn scalar(v: &Value, path: &str) -> Result<Scalar, String> {
    expect_class(v, path, "scalar")?;
    let Value::Object(obj) = v else { return err(path, "expected a numpy scalar") };
    let obj = obj.borrow();
    let [dt, data, ..] = obj.args.as_slice() else { return err(path, "numpy scalar needs a dtype and its bytes") };
    let d = dtype(dt, path)?;
    let Value::Bytes(b) = data else { return err(path, "numpy scalar data is not bytes") };
    if b.len() != d.dtype.size() {
        return err(path, format!("numpy scalar of {} bytes for {}", b.len(), d.dtype.name()));
    }
    Ok(decode(d, b))
}

/// A numpy array read as f64, with its shape and original element type.
#[derive(Clone, Debug, PartialEq)]
pub struct NdArray {
    pub shape: Vec<usize>,
    pub dtype: Dtype,
    pub data: Vec<f64>,
}

fn array_from_bytes(
    path: &str,
    d: NumpyDtype,
    shape: Vec<usize>,
    fortran: bool,
    raw: &[u8],
) -> Result<NdArray, String> {
    let count =
        shape.iter().try_fold(1usize, |a, &n| a.checked_mul(n)).ok_or_else(|| format!("{path}: shape overflows"))?;
    if count.checked_mul(d.dtype.size()) != Some(raw.len()) {
        return err(path, format!("array of shape {shape:?} ({}) holds {} bytes", d.dtype.name(), raw.len()));
    }
    if fortran && shape.len() > 1 {
        return err(path, "Fortran-ordered arrays are not read");
    }
    let data = raw
        .chunks_exact(d.dtype.size())
        .map(|c| match decode(d, c) {
            Scalar::F(f) => f,
            Scalar::I(i) => i as f64,
        })
        .collect();
    Ok(NdArray { shape, dtype: d.dtype, data })
}

fn shape_of(v: &Value, path: &str) -> Result<Vec<usize>, String> {
    items(v, path)?
        .iter()
        .map(|x| int(x, path).and_then(|i| usize::try_from(i).map_err(|_| format!("{path}: negative dimension"))))
        .collect()
}

/// A numpy array, pickled either as `_reconstruct(ndarray, (0,), b'b')` + `BUILD (version, shape, dtype,
/// is_fortran, raw)` (numpy's `ndarray.__reduce__`) or as `_frombuffer(buffer, dtype, shape, order)` (protocol 5).
pub fn ndarray(v: &Value, path: &str) -> Result<NdArray, String> {
    let Value::Object(o) = v else { return err(path, format!("expected a numpy array, found {}", v.kind())) };
    let (name, built, state, a) = {
        let o = o.borrow();
        (o.name().to_string(), o.built, o.state.clone(), o.args.clone())
    };
    match (name.as_str(), built) {
        ("_reconstruct", Built::Reduce) => {
            let Some(Value::Tuple(s)) = state else { return err(path, "numpy array without its state") };
            if s.len() != 5 {
                return err(path, format!("numpy array state has {} fields, expected 5", s.len()));
            }
            let shape = shape_of(&s[1], &format!("{path}.shape"))?;
            let d = dtype(&s[2], &format!("{path}.dtype"))?;
            let fortran = matches!(s[3], Value::Bool(true));
            let Value::Bytes(raw) = &s[4] else {
                return err(path, "numpy array data is not bytes (object arrays are not read)");
            };
            array_from_bytes(path, d, shape, fortran, raw)
        }
        ("_frombuffer", Built::Reduce) => {
            if a.len() != 4 {
                return err(path, "_frombuffer needs 4 arguments");
            }
            let Value::Bytes(raw) = &a[0] else { return err(path, "numpy buffer is not bytes") };
            let d = dtype(&a[1], &format!("{path}.dtype"))?;
            let shape = shape_of(&a[2], &format!("{path}.shape"))?;
            let fortran = matches!(&a[3], Value::Str(s) if &**s == "F");
            array_from_bytes(path, d, shape, fortran, raw)
        }
        _ => err(path, format!("expected a numpy array, found {}", v.kind())),
    }
}

/// A shapely geometry pickled as `shapely.io.from_wkb(bytes)` (shapely 2) or `shapely.wkb.loads(bytes)`.
pub fn geometry(v: &Value, path: &str) -> Result<Geometry, String> {
    let Value::Object(o) = v else { return err(path, format!("expected a shapely geometry, found {}", v.kind())) };
    let o = o.borrow();
    if !(o.name() == "from_wkb" || o.name() == "loads") || o.args.is_empty() {
        return err(path, format!("expected a shapely geometry, found {}", o.path()));
    }
    let Value::Bytes(b) = &o.args[0] else { return err(path, "shapely WKB is not bytes") };
    wkb::parse(b).map_err(|e| format!("{path}: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::RefCell;

    fn obj(name: &str, args: Vec<Value>, state: Option<Value>) -> Value {
        Value::Object(Rc::new(RefCell::new(super::super::pickle::Object {
            class: Rc::new(("numpy".into(), name.into())),
            built: Built::Reduce,
            args,
            state,
        })))
    }

    fn f8_dtype(order: &str) -> Value {
        obj(
            "dtype",
            vec![Value::Str("f8".into()), Value::Bool(false), Value::Bool(true)],
            Some(Value::Tuple(Rc::from(vec![Value::Int(3), Value::Str(order.into())]))),
        )
    }

    #[test]
    fn numpy_scalars_and_arrays_decode_in_both_byte_orders() {
        let s = obj("scalar", vec![f8_dtype("<"), Value::Bytes(Rc::from(1.5f64.to_le_bytes().to_vec()))], None);
        assert_eq!(number(&s, "x").unwrap(), 1.5);
        let s = obj("scalar", vec![f8_dtype(">"), Value::Bytes(Rc::from(1.5f64.to_be_bytes().to_vec()))], None);
        assert_eq!(number(&s, "x").unwrap(), 1.5);
        let raw: Vec<u8> = [1.0f64, 2.0, 3.0, 4.0, 5.0, 6.0].iter().flat_map(|x| x.to_le_bytes()).collect();
        let shape = Value::Tuple(Rc::from(vec![Value::Int(2), Value::Int(3)]));
        let a = obj(
            "_frombuffer",
            vec![Value::Bytes(Rc::from(raw.clone())), f8_dtype("<"), shape.clone(), Value::Str("C".into())],
            None,
        );
        let arr = ndarray(&a, "a").unwrap();
        assert_eq!(arr.shape, vec![2, 3]);
        assert_eq!(arr.data[5], 6.0);
        let bad = obj(
            "_frombuffer",
            vec![Value::Bytes(Rc::from(raw[..40].to_vec())), f8_dtype("<"), shape, Value::Str("C".into())],
            None,
        );
        assert!(ndarray(&bad, "poses").unwrap_err().contains("poses: array of shape [2, 3]"));
        let nan = obj("scalar", vec![f8_dtype("<"), Value::Bytes(Rc::from(f64::NAN.to_le_bytes().to_vec()))], None);
        assert!(number(&nan, "ego.x").unwrap_err().contains("ego.x: must be finite"));
    }
}
