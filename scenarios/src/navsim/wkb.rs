//! Well-known binary (WKB) geometries, as shapely pickles them (`shapely.io.from_wkb(bytes)`).
//!
//! # Scheme
//!
//! A geometry is a byte-order byte (0 big, 1 little endian), a u32 type and its coordinates. Both the ISO
//! (`1000`/`2000`/`3000` + type) and the extended (PostGIS: `0x80000000` Z, `0x40000000` M, `0x20000000` SRID
//! followed by a u32 SRID) flags are read; Z and M are dropped, s2sim is planar. Only the types a metric cache holds
//! are read: Point, LineString, Polygon. Counts are checked against the bytes left before anything is allocated.

/// A parsed geometry, 2-D.
#[derive(Clone, Debug, PartialEq)]
pub enum Geometry {
    Point([f64; 2]),
    LineString(Vec<[f64; 2]>),
    /// Exterior ring first, then holes; rings as stored (closed: last point = first).
    Polygon(Vec<Vec<[f64; 2]>>),
}

/// Why WKB could not be read.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum WkbError {
    #[error("WKB truncated at byte {0}")]
    Truncated(usize),
    #[error("WKB byte order {0} at byte {1}")]
    ByteOrder(u8, usize),
    #[error("WKB geometry type {0} is not read (Point, LineString, Polygon are)")]
    Type(u32),
    #[error("WKB has {0} bytes after the geometry")]
    Trailing(usize),
}

struct Cursor<'a> {
    b: &'a [u8],
    pos: usize,
    little: bool,
}

impl Cursor<'_> {
    fn u32(&mut self) -> Result<u32, WkbError> {
        let s = self.b.get(self.pos..self.pos + 4).ok_or(WkbError::Truncated(self.pos))?;
        self.pos += 4;
        let a = [s[0], s[1], s[2], s[3]];
        Ok(if self.little { u32::from_le_bytes(a) } else { u32::from_be_bytes(a) })
    }
    fn f64(&mut self) -> Result<f64, WkbError> {
        let s = self.b.get(self.pos..self.pos + 8).ok_or(WkbError::Truncated(self.pos))?;
        self.pos += 8;
        let mut a = [0u8; 8];
        a.copy_from_slice(s);
        Ok(if self.little { f64::from_le_bytes(a) } else { f64::from_be_bytes(a) })
    }
    fn points(&mut self, dims: usize) -> Result<Vec<[f64; 2]>, WkbError> {
        let n = self.u32()? as usize;
        // Check the count against what is left before allocating.
        if n.saturating_mul(8 * dims) > self.b.len() - self.pos.min(self.b.len()) {
            return Err(WkbError::Truncated(self.pos));
        }
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            let x = self.f64()?;
            let y = self.f64()?;
            for _ in 2..dims {
                self.f64()?;
            }
            out.push([x, y]);
        }
        Ok(out)
    }
}

/// Parses one WKB geometry (the whole buffer).
///
/// # Examples
///
/// ```
/// use scenarios::navsim::wkb::{parse, Geometry};
/// // shapely.to_wkb(Point(1, 2)) (little endian)
/// let mut b = vec![1u8, 1, 0, 0, 0];
/// b.extend(1f64.to_le_bytes());
/// b.extend(2f64.to_le_bytes());
/// assert_eq!(parse(&b).unwrap(), Geometry::Point([1.0, 2.0]));
/// ```
pub fn parse(bytes: &[u8]) -> Result<Geometry, WkbError> {
    let order = *bytes.first().ok_or(WkbError::Truncated(0))?;
    let little = match order {
        0 => false,
        1 => true,
        o => return Err(WkbError::ByteOrder(o, 0)),
    };
    let mut c = Cursor { b: bytes, pos: 1, little };
    let raw = c.u32()?;
    let mut dims = 2;
    if raw & 0x8000_0000 != 0 {
        dims += 1;
    }
    if raw & 0x4000_0000 != 0 {
        dims += 1;
    }
    if raw & 0x2000_0000 != 0 {
        c.u32()?; // SRID
    }
    let mut ty = raw & 0x0fff_ffff;
    match ty / 1000 {
        1 | 2 => dims += 1,
        3 => dims += 2,
        _ => {}
    }
    ty %= 1000;
    let g = match ty {
        1 => {
            let x = c.f64()?;
            let y = c.f64()?;
            for _ in 2..dims {
                c.f64()?;
            }
            Geometry::Point([x, y])
        }
        2 => Geometry::LineString(c.points(dims)?),
        3 => {
            let rings = c.u32()? as usize;
            if rings.saturating_mul(4) > bytes.len() {
                return Err(WkbError::Truncated(c.pos));
            }
            let mut out = Vec::with_capacity(rings);
            for _ in 0..rings {
                out.push(c.points(dims)?);
            }
            Geometry::Polygon(out)
        }
        t => return Err(WkbError::Type(t)),
    };
    if c.pos != bytes.len() {
        return Err(WkbError::Trailing(bytes.len() - c.pos));
    }
    Ok(g)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn polygon_le(ring: &[[f64; 2]]) -> Vec<u8> {
        let mut b = vec![1u8];
        b.extend(3u32.to_le_bytes());
        b.extend(1u32.to_le_bytes());
        b.extend((ring.len() as u32).to_le_bytes());
        for p in ring {
            b.extend(p[0].to_le_bytes());
            b.extend(p[1].to_le_bytes());
        }
        b
    }

    #[test]
    fn polygons_in_both_byte_orders_and_with_srid_and_z() {
        let ring = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.0]];
        let le = polygon_le(&ring);
        assert_eq!(parse(&le).unwrap(), Geometry::Polygon(vec![ring.to_vec()]));
        let mut be = vec![0u8];
        be.extend(3u32.to_be_bytes());
        be.extend(1u32.to_be_bytes());
        be.extend(4u32.to_be_bytes());
        for p in &ring {
            be.extend(p[0].to_be_bytes());
            be.extend(p[1].to_be_bytes());
        }
        assert_eq!(parse(&be).unwrap(), parse(&le).unwrap());
        // extended: SRID + Z
        let mut ez = vec![1u8];
        ez.extend((3u32 | 0x8000_0000 | 0x2000_0000).to_le_bytes());
        ez.extend(4326u32.to_le_bytes());
        ez.extend(1u32.to_le_bytes());
        ez.extend(4u32.to_le_bytes());
        for p in &ring {
            ez.extend(p[0].to_le_bytes());
            ez.extend(p[1].to_le_bytes());
            ez.extend(9.0f64.to_le_bytes());
        }
        assert_eq!(parse(&ez).unwrap(), Geometry::Polygon(vec![ring.to_vec()]));
    }

    #[test]
    fn bad_wkb_is_an_error() {
        let ring = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.0]];
        let b = polygon_le(&ring);
        for n in 0..b.len() {
            assert!(parse(&b[..n]).is_err(), "prefix {n}");
        }
        let mut huge = vec![1u8];
        huge.extend(2u32.to_le_bytes());
        huge.extend(u32::MAX.to_le_bytes());
        assert!(matches!(parse(&huge), Err(WkbError::Truncated(_))));
        let mut multi = vec![1u8];
        multi.extend(6u32.to_le_bytes());
        assert_eq!(parse(&multi), Err(WkbError::Type(6)));
        let mut trailing = b.clone();
        trailing.push(0);
        assert_eq!(parse(&trailing), Err(WkbError::Trailing(1)));
    }
}
