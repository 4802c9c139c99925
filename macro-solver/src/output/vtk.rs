//! ParaView-readable output, written by this module (VTK XML, version 1.0, little endian,
//! UInt64 headers, every array inline binary compressed by zlib in 32 KiB blocks, the
//! layout `vtkZLibDataCompressor` reads):
//!
//! - particles: one .vtu file (unstructured grid of vertex cells) per output time, each
//!   point with its particle `id` (the same particle keeps its id in every frame), indexed
//!   by a .pvd collection that is rewritten after every file, so a run stopped at any
//!   point leaves a valid time series;
//! - gridded fields: a .vti image (cell data on a regular grid), with NaN in empty cells.
//!
//! `tests/vtk_read.py` reads the files back with meshio and an XML parser of its own.

use base64::Engine;
use base64::engine::general_purpose::STANDARD as B64;
use flate2::Compression;
use flate2::write::ZlibEncoder;
use micro_pool::math::{Real, Vec2};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A point (or cell) field.
pub enum Field {
    /// One value per point.
    Scalar(&'static str, Vec<Real>),
    /// A 3-vector per point.
    Vector(&'static str, Vec<[Real; 3]>),
    /// A 3×3 tensor per point (row-major).
    Tensor(&'static str, Vec<[Real; 9]>),
}

impl Field {
    fn parts(&self) -> (&str, usize, Vec<u8>) {
        let bytes = |v: &mut dyn Iterator<Item = Real>| -> Vec<u8> {
            v.flat_map(|x| x.to_le_bytes()).collect()
        };
        match self {
            Field::Scalar(n, v) => (n, 1, bytes(&mut v.iter().copied())),
            Field::Vector(n, v) => (n, 3, bytes(&mut v.iter().flatten().copied())),
            Field::Tensor(n, v) => (n, 9, bytes(&mut v.iter().flatten().copied())),
        }
    }
}

/// Uncompressed size of a compression block.
const BLOCK: usize = 32 * 1024;

/// The inline binary text of one array: the base64 block header (block count, block size,
/// last block's size, each block's compressed size, as UInt64) and the base64 blocks.
fn encode(raw: &[u8]) -> String {
    let blocks: Vec<Vec<u8>> = raw
        .chunks(BLOCK)
        .map(|c| {
            let mut z = ZlibEncoder::new(Vec::new(), Compression::default());
            z.write_all(c).expect("writing to memory");
            z.finish().expect("writing to memory")
        })
        .collect();
    let last = match raw.len() % BLOCK {
        0 if raw.is_empty() => 0,
        0 => BLOCK,
        r => r,
    };
    let mut head: Vec<u64> = vec![blocks.len() as u64, BLOCK as u64, last as u64];
    head.extend(blocks.iter().map(|b| b.len() as u64));
    let head: Vec<u8> = head.iter().flat_map(|x| x.to_le_bytes()).collect();
    let data: Vec<u8> = blocks.concat();
    format!("{}{}", B64.encode(head), B64.encode(data))
}

fn array(out: &mut String, ty: &str, name: &str, comps: usize, raw: &[u8]) {
    out.push_str(&format!(
        "        <DataArray type=\"{ty}\" Name=\"{name}\" NumberOfComponents=\"{comps}\" format=\"binary\">\n          {}\n        </DataArray>\n",
        encode(raw)
    ));
}

fn header(kind: &str) -> String {
    format!(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"{kind}\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\" compressor=\"vtkZLibDataCompressor\">\n"
    )
}

fn write_file(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", path.display()))
}

/// Write one .vtu file of points (with their ids 0..n) and fields.
pub fn write_vtu(
    path: &Path,
    title: &str,
    points: &[Vec2],
    fields: Vec<Field>,
) -> anyhow::Result<()> {
    let n = points.len();
    let mut s = header("UnstructuredGrid");
    s.push_str(&format!(
        "  <!-- {} -->\n  <UnstructuredGrid>\n    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">\n      <PointData>\n",
        title.replace("--", "- -")
    ));
    let ids: Vec<u8> = (0..n as i64).flat_map(|i| i.to_le_bytes()).collect();
    array(&mut s, "Int64", "id", 1, &ids);
    for f in &fields {
        let (name, comps, raw) = f.parts();
        array(&mut s, "Float64", name, comps, &raw);
    }
    s.push_str("      </PointData>\n      <Points>\n");
    let xyz: Vec<u8> = points
        .iter()
        .flat_map(|p| [p.x, p.y, 0.0])
        .flat_map(|x| x.to_le_bytes())
        .collect();
    array(&mut s, "Float64", "Points", 3, &xyz);
    s.push_str("      </Points>\n      <Cells>\n");
    array(&mut s, "Int64", "connectivity", 1, &ids);
    let offsets: Vec<u8> = (1..=n as i64).flat_map(|i| i.to_le_bytes()).collect();
    array(&mut s, "Int64", "offsets", 1, &offsets);
    array(&mut s, "UInt8", "types", 1, &vec![1u8; n]);
    s.push_str("      </Cells>\n    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n");
    write_file(path, &s)
}

/// A regular grid of `nx` × `ny` cells of size `cell` from `origin` (the z extent one
/// cell thick).
pub struct Grid {
    /// Lower left corner.
    pub origin: Vec2,
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// Cell size.
    pub cell: Real,
}

/// Write one .vti image of cell fields on `grid` (each field's values cell by cell, x
/// fastest; NaN marks an empty cell).
pub fn write_vti(path: &Path, title: &str, grid: &Grid, fields: Vec<Field>) -> anyhow::Result<()> {
    let (nx, ny, c) = (grid.nx, grid.ny, grid.cell);
    let mut s = header("ImageData");
    s.push_str(&format!(
        "  <!-- {} -->\n  <ImageData WholeExtent=\"0 {nx} 0 {ny} 0 1\" Origin=\"{} {} {}\" Spacing=\"{c} {c} {c}\">\n    <Piece Extent=\"0 {nx} 0 {ny} 0 1\">\n      <CellData>\n",
        title.replace("--", "- -"),
        grid.origin.x,
        grid.origin.y,
        -0.5 * c
    ));
    for f in &fields {
        let (name, comps, raw) = f.parts();
        anyhow::ensure!(
            raw.len() == nx * ny * comps * 8,
            "{}: field {name} has {} values for {} cells",
            path.display(),
            raw.len() / 8 / comps,
            nx * ny
        );
        array(&mut s, "Float64", name, comps, &raw);
    }
    s.push_str("      </CellData>\n    </Piece>\n  </ImageData>\n</VTKFile>\n");
    write_file(path, &s)
}

/// A time series of .vtu files with its .pvd index.
pub struct Series {
    dir: PathBuf,
    stem: String,
    entries: Vec<(Real, String)>,
}

impl Series {
    /// A series writing `<dir>/<stem>_NNNNN.vtu` and `<dir>/<stem>.pvd`.
    pub fn new(dir: &Path, stem: &str) -> Self {
        Series {
            dir: dir.to_path_buf(),
            stem: stem.to_string(),
            entries: Vec::new(),
        }
    }

    /// A series that goes on after `entries` (times and file names) written before,
    /// e.g. by the run a checkpoint was taken from.
    pub fn resume(dir: &Path, stem: &str, entries: Vec<(Real, String)>) -> Self {
        Series {
            dir: dir.to_path_buf(),
            stem: stem.to_string(),
            entries,
        }
    }

    /// The times and file names written so far.
    pub fn entries(&self) -> &[(Real, String)] {
        &self.entries
    }

    /// Add one time.
    pub fn write(&mut self, time: Real, points: &[Vec2], fields: Vec<Field>) -> anyhow::Result<()> {
        let file = format!("{}_{:05}.vtu", self.stem, self.entries.len());
        write_vtu(
            &self.dir.join(&file),
            &format!("{} t = {time}", self.stem),
            points,
            fields,
        )?;
        self.entries.push((time, file));
        self.write_index()
    }

    fn write_index(&self) -> anyhow::Result<()> {
        write_index(&self.dir, &self.stem, &self.entries)
    }
}

/// Write `<dir>/<stem>.pvd`, the collection of `entries` (time, file).
pub fn write_index(dir: &Path, stem: &str, entries: &[(Real, String)]) -> anyhow::Result<()> {
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n",
    );
    for (t, f) in entries {
        s.push_str(&format!(
            "    <DataSet timestep=\"{t:.9e}\" group=\"\" part=\"0\" file=\"{f}\"/>\n"
        ));
    }
    s.push_str("  </Collection>\n</VTKFile>\n");
    let path = dir.join(format!("{stem}.pvd"));
    std::fs::write(&path, s).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use flate2::read::ZlibDecoder;
    use std::io::Read;

    /// Decode one inline array as a reader does: the header, then the blocks.
    fn decode(text: &str) -> Vec<u8> {
        let head_len = |nb: usize| (3 + nb) * 8;
        // The header's base64 length: 4 characters per 3 bytes, padded.
        let first = B64.decode(&text[..32]).unwrap();
        let nb = u64::from_le_bytes(first[..8].try_into().unwrap()) as usize;
        let h64 = head_len(nb).div_ceil(3) * 4;
        let head = B64.decode(&text[..h64]).unwrap();
        let sizes: Vec<usize> = (0..nb)
            .map(|i| u64::from_le_bytes(head[24 + 8 * i..32 + 8 * i].try_into().unwrap()) as usize)
            .collect();
        let data = B64.decode(&text[h64..]).unwrap();
        let (mut out, mut at) = (Vec::new(), 0);
        for s in sizes {
            ZlibDecoder::new(&data[at..at + s])
                .read_to_end(&mut out)
                .unwrap();
            at += s;
        }
        out
    }

    #[test]
    fn arrays_decode_to_their_bytes_in_one_and_many_blocks() {
        for n in [0usize, 5, BLOCK / 8, 3 * BLOCK / 8 + 17] {
            let raw: Vec<u8> = (0..n as u64)
                .flat_map(|i| (i as f64 * 0.5).to_le_bytes())
                .collect();
            assert_eq!(decode(&encode(&raw)), raw, "{n} values");
        }
    }
}
