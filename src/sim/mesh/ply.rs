//! PLY (ascii, binary little- and big-endian), read as it streams: the `vertex` element's x, y, z
//! and the `face` element's `vertex_indices` (or `vertex_index`) lists; every other element and
//! property is skipped. Memory is that of the mesh, as for OBJ: ply-rs, which this replaces, kept
//! a map of named properties per element, 941 MB for a 102 MB file of 1.3 M faces. A header that
//! declares more elements than the file can hold is refused before anything is allocated.

use super::{Indexed, fan};
use std::io::{BufRead, Read};
use std::path::Path;

/// The longest header line, text body line, and the most corners of one face that are read.
const MAX_HEADER_LINE: usize = 4096;
const MAX_LINE: usize = 1 << 20;
const MAX_CORNERS: usize = 1 << 16;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Ascii,
    Little,
    Big,
}

#[derive(Debug, Clone, Copy)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn named(name: &str) -> Result<Self, String> {
        Ok(match name {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return Err(format!("unknown property type {name:?}")),
        })
    }

    fn bytes(self) -> u64 {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }
}

#[derive(Debug)]
enum Property {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Debug)]
struct Element {
    name: String,
    count: u64,
    properties: Vec<(String, Property)>,
}

impl Element {
    /// The fewest bytes one item takes: its scalars (a list: its count), or in text a character
    /// and a separator each.
    fn min_bytes(&self, format: Format) -> u64 {
        let each = |p: &Property| match (format, p) {
            (Format::Ascii, _) => 2,
            (_, Property::Scalar(s)) => s.bytes(),
            (_, Property::List { count, .. }) => count.bytes(),
        };
        self.properties.iter().map(|(_, p)| each(p)).sum()
    }
}

/// The header: the format, then each element with its properties, in file order.
fn header(r: &mut impl BufRead) -> Result<(Format, Vec<Element>), String> {
    let mut line = String::new();
    let mut next = |line: &mut String| -> Result<(), String> {
        line.clear();
        match r.by_ref().take(MAX_HEADER_LINE as u64).read_line(line) {
            Ok(0) => Err("the header ends before end_header".into()),
            Ok(_) if !line.ends_with('\n') => Err(format!("a header line longer than {MAX_HEADER_LINE} bytes, or not ended")),
            Ok(_) => Ok(()),
            Err(e) => Err(format!("header: {e}")),
        }
    };
    next(&mut line)?;
    if line.trim_end() != "ply" {
        return Err("does not start with \"ply\"".into());
    }
    let (mut format, mut elements) = (None, Vec::<Element>::new());
    loop {
        next(&mut line)?;
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["end_header"] => break,
            ["format", f, _version] => {
                format = Some(match *f {
                    "ascii" => Format::Ascii,
                    "binary_little_endian" => Format::Little,
                    "binary_big_endian" => Format::Big,
                    _ => return Err(format!("unknown format {f:?}")),
                })
            }
            ["element", name, count] => elements.push(Element { name: (*name).into(), count: count.parse().map_err(|_| format!("element {name}: bad count {count:?}"))?, properties: Vec::new() }),
            ["property", "list", count, item, name] => elements.last_mut().ok_or("a property before any element")?.properties.push(((*name).into(), Property::List { count: Scalar::named(count)?, item: Scalar::named(item)? })),
            ["property", kind, name] => elements.last_mut().ok_or("a property before any element")?.properties.push(((*name).into(), Property::Scalar(Scalar::named(kind)?))),
            ["comment", ..] | ["obj_info", ..] | [] => {}
            _ => return Err(format!("header line {:?} is not PLY", line.trim_end())),
        }
    }
    Ok((format.ok_or("no format line")?, elements))
}

/// The body's values, one at a time.
struct Values<R> {
    r: R,
    format: Format,
    /// Text: the current line and where in it the next token starts.
    line: String,
    at: usize,
}

impl<R: BufRead> Values<R> {
    fn next(&mut self, s: Scalar) -> Result<f64, String> {
        if self.format == Format::Ascii {
            return self.token()?.parse::<f64>().map_err(|_| "a value that is not a number".to_string());
        }
        let mut b = [0u8; 8];
        let n = s.bytes() as usize;
        self.r.read_exact(&mut b[..n]).map_err(|_| "the file ends inside its elements".to_string())?;
        let big = self.format == Format::Big;
        let bytes = |b: &[u8]| -> [u8; 8] {
            let mut a = [0u8; 8];
            a[..b.len()].copy_from_slice(b);
            if big {
                a[..b.len()].reverse();
            }
            a
        };
        let a = bytes(&b[..n]);
        Ok(match s {
            Scalar::I8 => f64::from(a[0] as i8),
            Scalar::U8 => f64::from(a[0]),
            Scalar::I16 => f64::from(i16::from_le_bytes([a[0], a[1]])),
            Scalar::U16 => f64::from(u16::from_le_bytes([a[0], a[1]])),
            Scalar::I32 => f64::from(i32::from_le_bytes([a[0], a[1], a[2], a[3]])),
            Scalar::U32 => f64::from(u32::from_le_bytes([a[0], a[1], a[2], a[3]])),
            Scalar::F32 => f64::from(f32::from_le_bytes([a[0], a[1], a[2], a[3]])),
            Scalar::F64 => f64::from_le_bytes(a),
        })
    }

    fn token(&mut self) -> Result<&str, String> {
        loop {
            let rest = &self.line[self.at..];
            let start = rest.len() - rest.trim_start().len();
            if start < rest.len() {
                let len = rest[start..].find(char::is_whitespace).unwrap_or(rest.len() - start);
                let (a, b) = (self.at + start, self.at + start + len);
                self.at = b;
                return Ok(&self.line[a..b]);
            }
            self.line.clear();
            self.at = 0;
            match self.r.by_ref().take(MAX_LINE as u64).read_line(&mut self.line) {
                Ok(0) => return Err("the file ends inside its elements".into()),
                Ok(n) if n == MAX_LINE && !self.line.ends_with('\n') => return Err(format!("a line longer than {MAX_LINE} bytes")),
                Ok(_) => {}
                Err(e) => return Err(e.to_string()),
            }
        }
    }

    /// A list's count, checked.
    fn count(&mut self, s: Scalar) -> Result<usize, String> {
        let n = self.next(s)?;
        if !(0.0..=MAX_CORNERS as f64).contains(&n) || n.fract() != 0.0 {
            return Err(format!("a list of {n} values (at most {MAX_CORNERS})"));
        }
        Ok(n as usize)
    }
}

pub(super) fn load(path: &Path) -> Result<Indexed, String> {
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let size = file.metadata().map_err(|e| e.to_string())?.len();
    let mut r = std::io::BufReader::new(file);
    let (format, elements) = header(&mut r)?;
    for e in &elements {
        if e.count.saturating_mul(e.min_bytes(format)) > size {
            return Err(format!("element {} declares {} items, more than the file's {size} bytes hold", e.name, e.count));
        }
    }
    let mut values = Values { r, format, line: String::new(), at: 0 };
    let (mut m, mut corners) = (Indexed::default(), Vec::new());
    for e in elements.iter().filter(|e| !e.properties.is_empty()) {
        let vertex = e.name == "vertex";
        if vertex {
            m.positions.reserve(e.count as usize);
        }
        for item in 0..e.count {
            let (mut xyz, mut face) = ([None; 3], false);
            corners.clear();
            for (name, p) in &e.properties {
                match p {
                    Property::Scalar(s) => {
                        let v = values.next(*s)?;
                        if vertex && let Some(axis) = ["x", "y", "z"].iter().position(|a| a == name) {
                            xyz[axis] = Some(v);
                        }
                    }
                    Property::List { count, item: s } => {
                        let n = values.count(*count)?;
                        let indices = e.name == "face" && (name == "vertex_indices" || name == "vertex_index");
                        for _ in 0..n {
                            let v = values.next(*s)?;
                            if indices {
                                if v < 0.0 || v.fract() != 0.0 {
                                    return Err(format!("face {item}: vertex index {v}"));
                                }
                                corners.push(v as usize);
                            }
                        }
                        face |= indices;
                    }
                }
            }
            if vertex {
                let [x, y, z] = xyz;
                m.positions.push([x.ok_or("vertex without x")?, y.ok_or("vertex without y")?, z.ok_or("vertex without z")?]);
            } else if face {
                // Indices are checked against the vertices once all are read.
                fan(&corners, u32::MAX as usize, &mut m.faces).map_err(|e| format!("face {item}: {e}"))?;
            }
        }
    }
    if m.positions.is_empty() && !elements.iter().any(|e| e.name == "vertex") {
        return Err("no vertex element".into());
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A square of two triangles and a lone quad, with properties and an element that are skipped.
    const HEADER: &str = "element vertex 4\nproperty float x\nproperty float nx\nproperty float y\nproperty double z\nelement face 2\nproperty uchar flags\nproperty list uchar int vertex_indices\nproperty list uchar float texcoord\nelement edge 1\nproperty int a\nend_header\n";
    const XYZ: [[f64; 3]; 4] = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.5], [0.0, 1.0, -2.0]];

    fn file(format: &str, body: &[u8]) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.ply");
        let mut bytes = format!("ply\nformat {format} 1.0\ncomment made by a test\n{HEADER}").into_bytes();
        bytes.extend_from_slice(body);
        std::fs::write(&path, bytes).unwrap();
        (dir, path)
    }

    fn binary(big: bool) -> Vec<u8> {
        let mut b = Vec::new();
        let mut put = |v: &[u8]| b.extend(if big { v.iter().rev().copied().collect::<Vec<u8>>() } else { v.to_vec() });
        for v in XYZ {
            put(&(v[0] as f32).to_le_bytes());
            put(&7.0f32.to_le_bytes());
            put(&(v[1] as f32).to_le_bytes());
            put(&v[2].to_le_bytes());
        }
        for (flags, corners) in [(1u8, &[0i32, 1, 2][..]), (0, &[0, 2, 3, 1][..])] {
            put(&[flags]);
            put(&[corners.len() as u8]);
            corners.iter().for_each(|c| put(&c.to_le_bytes()));
            put(&[2]);
            put(&0.5f32.to_le_bytes());
            put(&0.25f32.to_le_bytes());
        }
        put(&9i32.to_le_bytes());
        b
    }

    #[test]
    fn ascii_and_both_binary_orders_read_the_same_mesh() {
        let text = "0 7 0 0\n1 7 0 0\n1 7 1 0.5\n0 7 1 -2\n1 3 0 1 2 2 0.5 0.25\n0 4 0 2 3 1 2 0.5 0.25\n9\n";
        let want = Indexed { positions: XYZ.to_vec(), faces: vec![[0, 1, 2], [0, 2, 3], [0, 3, 1]] };
        for (format, body) in [("ascii", text.as_bytes().to_vec()), ("binary_little_endian", binary(false)), ("binary_big_endian", binary(true))] {
            let (_dir, path) = file(format, &body);
            assert_eq!(load(&path).unwrap(), want, "{format}");
        }
    }

    #[test]
    fn counts_the_file_cannot_hold_and_cut_files_are_refused_by_reason() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("huge.ply");
        std::fs::write(&path, "ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n").unwrap();
        let started = std::time::Instant::now();
        let e = load(&path).unwrap_err();
        assert!(e.contains("declares 1000000000000000 items"), "{e}");
        assert!(started.elapsed().as_secs() < 1);
        let body = binary(false);
        let (_dir, cut) = file("binary_little_endian", &body[..body.len() - 10]);
        assert!(load(&cut).unwrap_err().contains("ends inside its elements"));
        let (_dir, bad) = file("binary_middle_endian", &body);
        assert!(load(&bad).unwrap_err().contains("unknown format"));
    }
}
