//! Export of a recording to VTK XML files (ParaView, VisIt, VTK readers).
//!
//! Per frame `i` (six digits): `fields_{i}.vtr`, a rectilinear grid with the
//! cell fields as cell data (node coordinates from the run's grid, so origin
//! and spacing are exact in f64), and `parcels_{i}.vtp`, poly data with one
//! vertex per parcel and point data `velocity` (3 components), `radius`,
//! `count` and `species`. `fields.pvd` and `parcels.pvd` collect them with the
//! frames' simulated times. Arrays are Float64 (species UInt16), base64
//! binary, written by the `vtkio` crate.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use vtkio::model::{
    Attribute, Attributes, ByteOrder, Coordinates, DataSet, Extent, PolyDataPiece,
    RectilinearGridPiece, Version, VertexNumbers, Vtk,
};

use crate::{GridInfo, Reader, RecordError};

/// What [`export_vtk`] wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VtkExport {
    /// One `.vtr` per frame, in frame order.
    pub field_files: Vec<PathBuf>,
    /// One `.vtp` per frame, in frame order.
    pub parcel_files: Vec<PathBuf>,
    /// The collection of the field files (`fields.pvd`).
    pub fields_pvd: PathBuf,
    /// The collection of the parcel files (`parcels.pvd`).
    pub parcels_pvd: PathBuf,
}

/// A parcels file with no parcels but the same arrays.
const EMPTY_PARCELS_VTP: &str = r#"<?xml version="1.0"?>
<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt64">
  <PolyData>
    <Piece NumberOfPoints="0" NumberOfVerts="0" NumberOfLines="0" NumberOfStrips="0" NumberOfPolys="0">
      <PointData Vectors="velocity">
        <DataArray type="Float64" Name="velocity" NumberOfComponents="3" format="ascii"></DataArray>
        <DataArray type="Float64" Name="radius" format="ascii"></DataArray>
        <DataArray type="Float64" Name="count" format="ascii"></DataArray>
        <DataArray type="UInt16" Name="species" format="ascii"></DataArray>
      </PointData>
      <Points>
        <DataArray type="Float64" NumberOfComponents="3" format="ascii"></DataArray>
      </Points>
      <Verts>
        <DataArray type="Int64" Name="connectivity" format="ascii"></DataArray>
        <DataArray type="Int64" Name="offsets" format="ascii"></DataArray>
      </Verts>
    </Piece>
  </PolyData>
</VTKFile>
"#;

fn vtk_err(path: &Path) -> impl FnOnce(vtkio::Error) -> RecordError + '_ {
    move |e| RecordError::Vtk {
        path: path.to_path_buf(),
        message: format!("{e:?}"),
    }
}

fn nodes(grid: &GridInfo, axis: usize) -> Vec<f64> {
    (0..=grid.cells[axis])
        .map(|i| grid.origin[axis] + i as f64 * grid.spacing[axis])
        .collect()
}

fn write_vtk(data: DataSet, path: &Path) -> Result<(), RecordError> {
    Vtk {
        version: Version::new_xml(1, 0),
        title: String::new(),
        byte_order: ByteOrder::LittleEndian,
        data,
        file_path: None,
    }
    .export(path)
    .map_err(vtk_err(path))
}

fn write_pvd(path: &Path, entries: &[(f64, String)]) -> Result<(), RecordError> {
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n",
    );
    for (time, file) in entries {
        let _ = writeln!(
            s,
            "    <DataSet timestep=\"{time:?}\" group=\"\" part=\"0\" file=\"{file}\"/>"
        );
    }
    s.push_str("  </Collection>\n</VTKFile>\n");
    std::fs::write(path, s).map_err(RecordError::io(path))
}

/// Writes every frame of `reader` to `out_dir` (created if missing) as VTK
/// XML files, plus a `.pvd` collection for the fields and one for the parcels.
///
/// When the frame has `fluid_velocity_x/y/z` the field file also has the
/// 3-component cell array `fluid_velocity`.
pub fn export_vtk(reader: &Reader, out_dir: impl AsRef<Path>) -> Result<VtkExport, RecordError> {
    let out = out_dir.as_ref();
    std::fs::create_dir_all(out).map_err(RecordError::io(out))?;
    let grid = &reader.metadata().ok_or(RecordError::MissingMetadata)?.grid;
    let mut ext = [0i32; 3];
    for (e, &n) in ext.iter_mut().zip(&grid.cells) {
        *e = i32::try_from(n).map_err(|_| RecordError::Vtk {
            path: out.to_path_buf(),
            message: format!("{n} cells along an axis is more than VTK can index"),
        })?;
    }
    let [nx, ny, nz] = ext;
    let mut result = VtkExport {
        field_files: Vec::new(),
        parcel_files: Vec::new(),
        fields_pvd: out.join("fields.pvd"),
        parcels_pvd: out.join("parcels.pvd"),
    };
    let (mut field_entries, mut parcel_entries) = (Vec::new(), Vec::new());
    for info in reader.frames() {
        let frame = reader.read_frame(info.index)?;

        let name = format!("fields_{:06}.vtr", info.index);
        let path = out.join(&name);
        let mut cell = Vec::new();
        for f in &frame.cell_fields {
            cell.push(Attribute::scalars(f.name.as_str(), 1).with_data(f.values.clone()));
        }
        if let (Some(u), Some(v), Some(w)) = (
            frame.field("fluid_velocity_x"),
            frame.field("fluid_velocity_y"),
            frame.field("fluid_velocity_z"),
        ) {
            let mut uvw = Vec::with_capacity(3 * u.len());
            for i in 0..u.len() {
                uvw.extend([u[i], v[i], w[i]]);
            }
            cell.push(Attribute::vectors("fluid_velocity").with_data(uvw));
        }
        let extent = Extent::Ranges([0..=nx, 0..=ny, 0..=nz]);
        let piece = RectilinearGridPiece {
            extent,
            coords: Coordinates {
                x: nodes(grid, 0).into(),
                y: nodes(grid, 1).into(),
                z: nodes(grid, 2).into(),
            },
            data: Attributes {
                point: Vec::new(),
                cell,
            },
        };
        write_vtk(DataSet::inline(piece), &path)?;
        result.field_files.push(path);
        field_entries.push((frame.time, name));

        let name = format!("parcels_{:06}.vtp", info.index);
        let path = out.join(&name);
        let p = &frame.parcels;
        let n = p.len() as u64;
        let flat = |v: &[[f64; 3]]| v.iter().flatten().copied().collect::<Vec<f64>>();
        let piece = PolyDataPiece {
            points: flat(&p.position).into(),
            verts: Some(VertexNumbers::XML {
                connectivity: (0..n).collect(),
                offsets: (1..=n).collect(),
            }),
            lines: None,
            polys: None,
            strips: None,
            data: Attributes {
                point: vec![
                    Attribute::vectors("velocity").with_data(flat(&p.velocity)),
                    Attribute::scalars("radius", 1).with_data(p.radius.clone()),
                    Attribute::scalars("count", 1).with_data(p.count.clone()),
                    Attribute::scalars("species", 1).with_data(p.species.clone()),
                ],
                cell: Vec::new(),
            },
        };
        if n == 0 {
            // vtkio leaves out NumberOfPoints for an empty piece, which VTK rejects.
            std::fs::write(&path, EMPTY_PARCELS_VTP).map_err(RecordError::io(&path))?;
        } else {
            write_vtk(DataSet::inline(piece), &path)?;
        }
        result.parcel_files.push(path);
        parcel_entries.push((frame.time, name));
    }
    write_pvd(&result.fields_pvd, &field_entries)?;
    write_pvd(&result.parcels_pvd, &parcel_entries)?;
    Ok(result)
}
