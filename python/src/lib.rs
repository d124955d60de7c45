//! `evox._evox`, the `evox` Python package's native module. Each function turns numpy arrays and
//! Python values into the library's types, runs the library with the GIL released (the node's own
//! code path: decoders, framing chain, model) and turns the result back into arrays. The package's
//! `__init__.py` builds the structured event arrays around it.

use evox::codec::Event;
use evox::frame::{Fit, FrameMode, Representation};
use evox::framing::FramingConfig;
use evox::model::{BackendKind, GRID, Model};
use evox::payload::Scan;
use evox::scan::PartialScan;
use numpy::{IntoPyArray, PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArray1, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use serde::de::IntoDeserializer;
use std::path::PathBuf;

fn os_error(e: impl std::fmt::Display) -> PyErr {
    PyOSError::new_err(e.to_string())
}

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// One of evox's config words (`pos`, `sobel`, `object`, ...) as its type.
fn word<'de, T: serde::Deserialize<'de>>(what: &str, s: &'de str) -> PyResult<T> {
    T::deserialize(s.into_deserializer()).map_err(|e: serde::de::value::Error| value_error(format!("{what} = {s:?}: {e}")))
}

/// Event columns of a file: t (µs), x, y, p, and the sensor's (width, height).
type Columns<'py> = (Bound<'py, PyArray1<i64>>, Bound<'py, PyArray1<u16>>, Bound<'py, PyArray1<u16>>, Bound<'py, PyArray1<bool>>, (u32, u32));

#[pyfunction]
#[pyo3(signature = (path, topic=None, sensor_size=None))]
fn read_event_columns(py: Python<'_>, path: PathBuf, topic: Option<String>, sensor_size: Option<(u32, u32)>) -> PyResult<Columns<'_>> {
    let f = py.detach(|| evox::recording::read_events(&path, topic.as_deref(), sensor_size)).map_err(os_error)?;
    let n = f.events.len();
    let (mut t, mut x, mut y, mut p) = (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
    for e in &f.events {
        t.push((e.t / 1000) as i64);
        x.push(e.x);
        y.push(e.y);
        p.push(e.p);
    }
    Ok((t.into_pyarray(py), x.into_pyarray(py), y.into_pyarray(py), p.into_pyarray(py), f.sensor))
}

/// The frames of every complete scan of events, as `evox frames` makes them.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
#[pyo3(signature = (t, x, y, p, sensor_size, mode, representation, window_us, size, fit, scan_frames))]
fn frame_columns<'py>(
    py: Python<'py>,
    t: PyReadonlyArray1<'py, i64>,
    x: PyReadonlyArray1<'py, u16>,
    y: PyReadonlyArray1<'py, u16>,
    p: PyReadonlyArray1<'py, bool>,
    sensor_size: (u32, u32),
    mode: &str,
    representation: &str,
    window_us: u64,
    size: Option<(usize, usize)>,
    fit: &str,
    scan_frames: usize,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let (t, x, y, p) = (t.as_slice()?, x.as_slice()?, y.as_slice()?, p.as_slice()?);
    if x.len() != t.len() || y.len() != t.len() || p.len() != t.len() {
        return Err(value_error("t, x, y and p must have one length"));
    }
    if let Some(i) = t.iter().position(|&v| v < 0) {
        return Err(value_error(format!("event {i}: time {} µs is negative", t[i])));
    }
    let cfg = FramingConfig {
        window_ns: window_us.saturating_mul(1000),
        mode: word::<FrameMode>("mode", mode)?,
        representation: word::<Representation>("representation", representation)?,
        out_size: size,
        fit: word::<Fit>("fit", fit)?,
        scan_frames,
        partial: PartialScan::Drop,
        find_revolution: false,
    };
    cfg.validate().map_err(value_error)?;
    let (width, height) = sensor_size;
    if !evox::codec::sensor_within_limits(width, height) || width == 0 || height == 0 {
        return Err(value_error(format!("sensor_size {width}x{height}: each side in 1..=32767, at most {} pixels", evox::codec::MAX_SENSOR_PIXELS)));
    }
    let events: Vec<Event> = (0..t.len()).map(|i| Event { t: t[i] as u64 * 1000, x: x[i], y: y[i], p: p[i] }).collect();
    let scans = py.detach(|| evox::framing::scans_offline(&cfg, evox::dataset::events_to_packets(&events, width, height), usize::MAX).0);
    let (w, h) = size.unwrap_or((width as usize, height as usize));
    let channels = cfg.mode.channels();
    let n = scans.len() * scan_frames;
    let data: Vec<f32> = scans.into_iter().flat_map(|s| s.data).collect();
    let shape: Vec<usize> = if channels == 1 { vec![n, h, w] } else { vec![n, channels, h, w] };
    data.into_pyarray(py).reshape(shape)
}

/// A trained model directory (`model.toml` + `model.bpk`), loaded once.
#[pyclass(name = "Model", module = "evox", frozen)]
struct PyModel {
    model: Model,
}

impl PyModel {
    /// A scan of `frames` ([T, H, W] or [T, C, H, W] float32) through the model, its view turned by
    /// `quarter_turns` (the node's `fusion.turn_views`).
    fn run(&self, py: Python<'_>, frames: PyReadonlyArrayDyn<'_, f32>, quarter_turns: usize) -> PyResult<Vec<f32>> {
        let dims = frames.shape().to_vec();
        let (t, c, h, w) = match dims[..] {
            [t, h, w] => (t, 1, h, w),
            [t, c, h, w] => (t, c, h, w),
            _ => return Err(value_error(format!("frames of shape {dims:?}: expected [T, H, W] or [T, C, H, W]"))),
        };
        let data = frames.as_slice().map_err(|_| value_error("frames must be a C-contiguous float32 array"))?.to_vec();
        let scan = Scan { seq: 0, start_ns: 0, end_ns: 0, frames: t, channels: c, height: h, width: w, events: 0, padded: 0, data, stamp_ns: 0, crop: Default::default() };
        py.detach(|| self.model.scan_probabilities(&scan, quarter_turns)).map_err(value_error)
    }
}

#[pymethods]
impl PyModel {
    #[new]
    #[pyo3(signature = (path=PathBuf::from("models/evox-tiny"), backend="flex"))]
    fn new(py: Python<'_>, path: PathBuf, backend: &str) -> PyResult<Self> {
        let backend = word::<BackendKind>("backend", backend)?;
        let model = py.detach(|| Model::load(&path, backend)).map_err(os_error)?;
        Ok(Self { model })
    }

    /// Sigmoid probabilities of one scan's frames, float32 [32, 32, 32]; with `quarter_turns`, the
    /// network's look from that many quarter turns on, turned back (as the node's n-th scan of an
    /// unbroken run is seen, n mod 4, with `fusion.turn_views`).
    #[pyo3(signature = (frames, quarter_turns=0))]
    fn probabilities<'py>(&self, py: Python<'py>, frames: PyReadonlyArrayDyn<'py, f32>, quarter_turns: usize) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        self.run(py, frames, quarter_turns)?.into_pyarray(py).reshape(vec![GRID, GRID, GRID])
    }

    /// The occupancy of one scan's frames at the model's p*, bool [32, 32, 32]; `quarter_turns` as
    /// for `probabilities`.
    #[pyo3(signature = (frames, quarter_turns=0))]
    fn reconstruct<'py>(&self, py: Python<'py>, frames: PyReadonlyArrayDyn<'py, f32>, quarter_turns: usize) -> PyResult<Bound<'py, PyArrayDyn<bool>>> {
        let p = self.model.manifest.threshold.miou;
        let occupied: Vec<bool> = self.run(py, frames, quarter_turns)?.into_iter().map(|v| v >= p).collect();
        occupied.into_pyarray(py).reshape(vec![GRID, GRID, GRID])
    }

    /// p*: the threshold the node binarises with.
    #[getter]
    fn threshold(&self) -> f32 {
        self.model.manifest.threshold.miou
    }

    /// The keyword arguments of `evox.frames` that make this model's input.
    #[getter]
    fn input_spec<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = &self.model.manifest.model.input;
        let d = PyDict::new(py);
        d.set_item("mode", name(&s.mode))?;
        d.set_item("representation", name(&s.representation))?;
        d.set_item("window_us", s.window_us)?;
        d.set_item("size", (s.size, s.size))?;
        d.set_item("fit", name(&s.fit))?;
        d.set_item("scan_frames", s.frames)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!("evox.Model({:?}: {}, p* {})", self.model.dir.display().to_string(), self.model.label(), self.threshold())
    }
}

/// An evox config word back from its type (what serde writes: `pos`, `sobel`, `object`).
fn name<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_value(v).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default()
}

/// Every VoxelGrid of an output MCAP on `topic`, as arrays.
#[pyfunction]
#[pyo3(signature = (path, topic="/evox/voxels"))]
fn read_voxels<'py>(py: Python<'py>, path: PathBuf, topic: &str) -> PyResult<Bound<'py, PyDict>> {
    let grids = py.detach(|| evox::recording::read_voxel_grids(&path, topic)).map_err(os_error)?;
    let n = grids.len();
    let cells = GRID * GRID * GRID;
    let (mut seq, mut start, mut end, mut stamp, mut threshold) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut occupancy, mut probability, mut crop, mut model) = (Vec::with_capacity(n * cells), Vec::with_capacity(n * cells), Vec::new(), Vec::new());
    for g in &grids {
        if g.occupancy.len() != cells {
            return Err(os_error(format!("{}: scan {} is not a {GRID}^3 grid", path.display(), g.scan_seq)));
        }
        seq.push(g.scan_seq as i64);
        start.push(evox::msgs::time_to_ns(&g.scan_start) as i64);
        end.push(evox::msgs::time_to_ns(&g.scan_end) as i64);
        stamp.push(evox::msgs::time_to_ns(&g.header.stamp) as i64);
        threshold.push(g.threshold);
        occupancy.extend(g.occupancy.iter().map(|&v| v != 0));
        // Grids published without probabilities (a ground truth) have none: NaN.
        match g.probability.len() == cells {
            true => probability.extend_from_slice(&g.probability),
            false => probability.extend(std::iter::repeat_n(f32::NAN, cells)),
        }
        crop.extend([g.crop_x, g.crop_y, g.crop_width as i32, g.crop_height as i32]);
        model.push(g.model.clone());
    }
    let d = PyDict::new(py);
    d.set_item("seq", seq.into_pyarray(py))?;
    d.set_item("start_ns", start.into_pyarray(py))?;
    d.set_item("end_ns", end.into_pyarray(py))?;
    d.set_item("stamp_ns", stamp.into_pyarray(py))?;
    d.set_item("threshold", threshold.into_pyarray(py))?;
    d.set_item("occupancy", occupancy.into_pyarray(py).reshape(vec![n, GRID, GRID, GRID])?)?;
    d.set_item("probability", probability.into_pyarray(py).reshape(vec![n, GRID, GRID, GRID])?)?;
    d.set_item("crop", crop.into_pyarray(py).reshape(vec![n, 4])?)?;
    d.set_item("model", model)?;
    Ok(d)
}

#[pymodule]
fn _evox(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(read_event_columns, m)?)?;
    m.add_function(wrap_pyfunction!(frame_columns, m)?)?;
    m.add_function(wrap_pyfunction!(read_voxels, m)?)?;
    m.add_class::<PyModel>()?;
    Ok(())
}
