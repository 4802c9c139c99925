//! ParaView-readable particle output: one .vtu file (XML unstructured grid of vertex
//! cells) per output time, indexed by a .pvd collection that is rewritten after every
//! file, so a run stopped at any point leaves a valid time series.

use micro_pool::math::{Real, Vec2};
use std::path::{Path, PathBuf};
use vtkio::model::{
    Attribute, Attributes, ByteOrder, CellType, Cells, DataSet, UnstructuredGridPiece, Version,
    VertexNumbers, Vtk,
};

/// A point field.
pub enum Field {
    /// One value per point.
    Scalar(&'static str, Vec<Real>),
    /// A 3-vector per point.
    Vector(&'static str, Vec<[Real; 3]>),
    /// A 3×3 tensor per point (row-major).
    Tensor(&'static str, Vec<[Real; 9]>),
}

/// Write one .vtu file of points with fields.
pub fn write_vtu(
    path: &Path,
    title: &str,
    points: &[Vec2],
    fields: Vec<Field>,
) -> anyhow::Result<()> {
    let n = points.len();
    let coords: Vec<Real> = points.iter().flat_map(|p| [p.x, p.y, 0.0]).collect();
    let mut attrs = Attributes::new();
    for f in fields {
        attrs.point.push(match f {
            Field::Scalar(name, v) => Attribute::scalars(name, 1).with_data(v),
            Field::Vector(name, v) => {
                Attribute::vectors(name).with_data(v.into_iter().flatten().collect::<Vec<Real>>())
            }
            Field::Tensor(name, v) => {
                Attribute::tensors(name).with_data(v.into_iter().flatten().collect::<Vec<Real>>())
            }
        });
    }
    let piece = UnstructuredGridPiece {
        points: coords.into(),
        cells: Cells {
            cell_verts: VertexNumbers::XML {
                connectivity: (0..n as u64).collect(),
                offsets: (1..=n as u64).collect(),
            },
            types: vec![CellType::Vertex; n],
        },
        data: attrs,
    };
    let vtk = Vtk {
        version: Version::new_xml(1, 0),
        title: title.to_string(),
        byte_order: ByteOrder::LittleEndian,
        data: DataSet::inline(piece),
        file_path: None,
    };
    vtk.export(path)
        .map_err(|e| anyhow::anyhow!("{}: cannot write VTK: {e}", path.display()))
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
        let mut s = String::from(
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n",
        );
        for (t, f) in &self.entries {
            s.push_str(&format!(
                "    <DataSet timestep=\"{t:.9e}\" group=\"\" part=\"0\" file=\"{f}\"/>\n"
            ));
        }
        s.push_str("  </Collection>\n</VTKFile>\n");
        let path = self.dir.join(format!("{}.pvd", self.stem));
        std::fs::write(&path, s).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }
}
