//! The Python package `raywave` (module `raywave._raywave`): scenes from TOML files or
//! numpy arrays, batch ray queries on numpy arrays (closest hit, any hit, spawned rays)
//! and renders to arrays, over the root crate's `Tracer` and `Renderer`.
//!
//! Query inputs are float32, C-contiguous and free of NaN, else a TypeError or ValueError
//! says which argument is wrong and how to fix it. Rays are written from the caller's
//! arrays straight into the device's upload buffer, and hits read from the readback
//! buffer straight into the result arrays (`Tracer::trace_with`): no copy in between.
//! The GIL is released while the device works; long calls report progress between
//! chunks of rays to an optional callback and stop at Ctrl-C.

use numpy::{
    Element, PyArray1, PyArray2, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyReadonlyArray3, PyReadonlyArrayDyn,
    PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyFileNotFoundError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use raywave::bvh::BvhPreset;
use raywave::gpu::{Context, ContextOptions, DeviceChoice};
use raywave::render::{Region, RenderOptions, Renderer};
use raywave::scene::{Backend, BvhLayout, Light, Material, Mesh, Plane, Precision, RayOrigin, Scene, Sphere};
use raywave::{Hit, Ray, SpawnTo, NO_HIT};
use std::ops::Range;
use std::path::PathBuf;
use std::sync::Mutex;

/// The host allocator of the `raywave` binary: large allocations (BVH builds, ray and hit
/// arrays) on transparent huge pages.
#[global_allocator]
static ALLOCATOR: raywave::gpu::HostAllocator = raywave::gpu::HostAllocator;

/// Rays per call into the device between two progress reports (and Ctrl-C checks).
const PROGRESS_CHUNK: usize = 1 << 20;

// The tracer is used with the GIL released, from whichever thread calls it.
const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<raywave::Tracer>();
};

/// A library error as the Python exception that fits: bad input (a scene file's error
/// with file:line:col, a setting, a limit, a device choice) is a ValueError, a missing
/// file a FileNotFoundError, anything else (Vulkan, the driver) a RuntimeError.
fn to_py(e: raywave::Error) -> PyErr {
    let msg = e.to_string();
    match &e {
        raywave::Error::Io { error, .. } if error.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(msg)
        }
        e if e.is_bad_input() => PyValueError::new_err(msg),
        _ => PyRuntimeError::new_err(msg),
    }
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into())
}

fn shape_text(cols: Option<usize>) -> String {
    match cols {
        Some(c) => format!("(N, {c})"),
        None => "(N,)".into(),
    }
}

/// `obj` as an array of shape (N, cols) (or (N,) when `cols` is None) of exactly `T`
/// (`tname` its numpy name), C-contiguous: a TypeError for anything but such an array
/// of that dtype, a ValueError for a wrong shape or a strided layout.
fn strict_array<'py, T: Element>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    tname: &str,
    cols: Option<usize>,
) -> PyResult<PyReadonlyArrayDyn<'py, T>> {
    let py = obj.py();
    let shape = shape_text(cols);
    let Ok(arr) = obj.cast::<PyUntypedArray>() else {
        return Err(PyTypeError::new_err(format!(
            "{name} must be a numpy array of {tname} with shape {shape}, got {}: pass np.asarray({name}, dtype=np.{tname})",
            type_name(obj)
        )));
    };
    let dtype = arr.dtype();
    if !dtype.is_equiv_to(&numpy::dtype::<T>(py)) {
        return Err(PyTypeError::new_err(format!(
            "{name} has dtype {dtype}, expected {tname}: pass {name}.astype(np.{tname})"
        )));
    }
    let dims = arr.shape();
    let ok = match cols {
        Some(c) => dims.len() == 2 && dims[1] == c,
        None => dims.len() == 1,
    };
    if !ok {
        return Err(PyValueError::new_err(format!("{name} must have shape {shape}, got {dims:?}")));
    }
    if !arr.is_c_contiguous() {
        return Err(PyValueError::new_err(format!(
            "{name} is not C-contiguous (a strided view, a slice with a step, or a transposed array): \
             pass np.ascontiguousarray({name})"
        )));
    }
    Ok(arr.cast::<PyArrayDyn<T>>()?.try_readonly()?)
}

/// The first row of a (N, cols) slice holding a NaN, if any.
fn nan_row(values: &[f32], cols: usize) -> Option<usize> {
    values.iter().position(|v| v.is_nan()).map(|i| i / cols)
}

fn no_nan(values: &[f32], name: &str, cols: usize) -> PyResult<()> {
    match nan_row(values, cols) {
        Some(row) => Err(PyValueError::new_err(format!("{name}[{row}] is NaN: every ray component must be a number"))),
        None => Ok(()),
    }
}

/// tmin or tmax: one number for every ray, or a float32 array of one per ray.
enum Limit<'py> {
    All(f32),
    Each(PyReadonlyArrayDyn<'py, f32>),
}

impl<'py> Limit<'py> {
    fn read(obj: Option<&Bound<'py, PyAny>>, name: &str, default: f32, n: usize) -> PyResult<Limit<'py>> {
        let Some(obj) = obj.filter(|o| !o.is_none()) else { return Ok(Limit::All(default)) };
        let limit = if obj.cast::<PyUntypedArray>().is_ok() {
            let arr = strict_array::<f32>(obj, name, "float32", None)?;
            let len = arr.as_slice()?.len();
            if len != n {
                return Err(PyValueError::new_err(format!("{name} has {len} values for {n} rays: give one per ray")));
            }
            no_nan(arr.as_slice()?, name, 1)?;
            Limit::Each(arr)
        } else {
            let Ok(v) = obj.extract::<f64>() else {
                return Err(PyTypeError::new_err(format!(
                    "{name} must be a number or a float32 array of shape (N,), got {}",
                    type_name(obj)
                )));
            };
            if v.is_nan() {
                return Err(PyValueError::new_err(format!("{name} is NaN: give a number (inf is allowed)")));
            }
            Limit::All(v as f32)
        };
        Ok(limit)
    }

    fn values(&self) -> PyResult<LimitValues<'_>> {
        Ok(match self {
            Limit::All(v) => LimitValues::All(*v),
            Limit::Each(a) => LimitValues::Each(a.as_slice()?),
        })
    }
}

#[derive(Clone, Copy)]
enum LimitValues<'a> {
    All(f32),
    Each(&'a [f32]),
}

impl LimitValues<'_> {
    fn at(&self, i: usize) -> f32 {
        match self {
            LimitValues::All(v) => *v,
            LimitValues::Each(a) => a[i],
        }
    }
}

/// A caller's rays, checked: origins and directions (N, 3), tmin and tmax.
struct Rays<'py> {
    origins: PyReadonlyArrayDyn<'py, f32>,
    directions: PyReadonlyArrayDyn<'py, f32>,
    tmin: Limit<'py>,
    tmax: Limit<'py>,
    n: usize,
}

impl<'py> Rays<'py> {
    fn read(
        origins: &Bound<'py, PyAny>,
        directions: &Bound<'py, PyAny>,
        tmin: Option<&Bound<'py, PyAny>>,
        tmax: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Rays<'py>> {
        let o = strict_array::<f32>(origins, "origins", "float32", Some(3))?;
        let d = strict_array::<f32>(directions, "directions", "float32", Some(3))?;
        let (no, nd) = (o.as_slice()?.len() / 3, d.as_slice()?.len() / 3);
        if no != nd {
            return Err(PyValueError::new_err(format!("{no} origins for {nd} directions: give one of each per ray")));
        }
        no_nan(o.as_slice()?, "origins", 3)?;
        no_nan(d.as_slice()?, "directions", 3)?;
        let tmin = Limit::read(tmin, "tmin", 0.0, no)?;
        let tmax = Limit::read(tmax, "tmax", f32::INFINITY, no)?;
        Ok(Rays { origins: o, directions: d, tmin, tmax, n: no })
    }

    fn slices(&self) -> PyResult<RaySlices<'_>> {
        Ok(RaySlices {
            o: self.origins.as_slice()?,
            d: self.directions.as_slice()?,
            tmin: self.tmin.values()?,
            tmax: self.tmax.values()?,
        })
    }
}

/// The rays' data, borrowed for the time the GIL is released.
#[derive(Clone, Copy)]
struct RaySlices<'a> {
    o: &'a [f32],
    d: &'a [f32],
    tmin: LimitValues<'a>,
    tmax: LimitValues<'a>,
}

impl RaySlices<'_> {
    /// Rays `first..first + out.len()` written into `out` (the device's upload buffer).
    fn fill(&self, first: usize, out: &mut [Ray]) {
        for (k, ray) in out.iter_mut().enumerate() {
            let i = first + k;
            let (o, d) = (&self.o[3 * i..3 * i + 3], &self.d[3 * i..3 * i + 3]);
            *ray = Ray {
                origin: [o[0], o[1], o[2]],
                tmin: self.tmin.at(i),
                dir: [d[0], d[1], d[2]],
                tmax: self.tmax.at(i),
            };
        }
    }
}

/// Run `work` over `0..n` in chunks of `PROGRESS_CHUNK` with the GIL released; between
/// chunks, Ctrl-C (KeyboardInterrupt) stops the call and `progress(done, total)` is called.
fn in_chunks(
    py: Python<'_>,
    n: usize,
    progress: Option<&Bound<'_, PyAny>>,
    mut work: impl FnMut(Range<usize>) -> raywave::Result<()> + Send,
) -> PyResult<()> {
    for start in (0..n).step_by(PROGRESS_CHUNK) {
        let range = start..(start + PROGRESS_CHUNK).min(n);
        let end = range.end;
        py.detach(|| work(range)).map_err(to_py)?;
        py.check_signals()?;
        if let Some(cb) = progress {
            cb.call1((end, n))?;
        }
    }
    Ok(())
}

fn device_choice(device: Option<&Bound<'_, PyAny>>) -> PyResult<DeviceChoice> {
    let Some(d) = device.filter(|d| !d.is_none()) else { return Ok(DeviceChoice::Best) };
    if let Ok(i) = d.extract::<usize>() {
        return Ok(DeviceChoice::Index(i));
    }
    if let Ok(s) = d.extract::<String>() {
        return Ok(DeviceChoice::Name(s));
    }
    Err(PyTypeError::new_err(format!(
        "device must be None (the best device), an index or part of a name (raywave.devices()), got {}",
        type_name(d)
    )))
}

/// A context for `scene`: the scene's SIMD
/// lanes on lavapipe are a request that the process's first context settles
/// (`raywave::render::cpu_lanes`).
fn context(py: Python<'_>, device: DeviceChoice, scene: &Scene) -> PyResult<Context> {
    let cpu_lanes = Some(raywave::render::cpu_lanes(scene));
    py.detach(|| Context::new(&ContextOptions { device, validation: None, cpu_lanes, ..Default::default() }))
        .map_err(to_py)
}

/// Values of a float array of shape (N, cols) or (N,), float32 or float64, any layout,
/// copied (scene building, not queries): a TypeError for other dtypes, ValueError for
/// other shapes and for values that are not finite.
fn scene_floats(obj: &Bound<'_, PyAny>, name: &str, cols: Option<usize>) -> PyResult<Vec<f32>> {
    let shape = shape_text(cols);
    let Ok(arr) = obj.cast::<PyUntypedArray>() else {
        return Err(PyTypeError::new_err(format!(
            "{name} must be a numpy array of float32 or float64 with shape {shape}, got {}",
            type_name(obj)
        )));
    };
    let dims = arr.shape().to_vec();
    let ok = match cols {
        Some(c) => dims.len() == 2 && dims[1] == c,
        None => dims.len() == 1,
    };
    let values: Vec<f32> = if let Ok(a) = arr.cast::<PyArrayDyn<f32>>() {
        a.try_readonly()?.as_array().iter().copied().collect()
    } else if let Ok(a) = arr.cast::<PyArrayDyn<f64>>() {
        a.try_readonly()?.as_array().iter().map(|&v| v as f32).collect()
    } else {
        return Err(PyTypeError::new_err(format!("{name} has dtype {}, expected float32 or float64", arr.dtype())));
    };
    if !ok {
        return Err(PyValueError::new_err(format!("{name} must have shape {shape}, got {dims:?}")));
    }
    let width = cols.unwrap_or(1);
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{name}[{}] is not finite: scene coordinates must be finite float32 numbers",
            i / width
        )));
    }
    Ok(values)
}

fn vec3s(values: &[f32]) -> Vec<glam::Vec3> {
    values.chunks_exact(3).map(glam::Vec3::from_slice).collect()
}

fn vec3(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<glam::Vec3> {
    let v: [f32; 3] = obj
        .extract()
        .map_err(|_| PyTypeError::new_err(format!("{name} must be three numbers (x, y, z), got {}", type_name(obj))))?;
    if v.iter().any(|c| !c.is_finite()) {
        return Err(PyValueError::new_err(format!("{name} must be finite, got {v:?}")));
    }
    Ok(glam::Vec3::from(v))
}

/// A scene: spheres, planes and triangle meshes (and, from a TOML file, every shape,
/// material and light the format has).
#[pyclass(module = "raywave", name = "Scene")]
#[derive(Clone)]
struct PyScene {
    scene: Scene,
}

impl PyScene {
    /// No objects or lights; one grey diffuse material; the default scene's camera.
    fn empty() -> PyScene {
        let mut scene = raywave::scene::default_scene();
        scene.lights.clear();
        scene.spheres.clear();
        scene.planes.clear();
        scene.meshes.clear();
        scene.materials = vec![Material::diffuse("default", glam::Vec3::splat(0.8))];
        PyScene { scene }
    }
}

#[pymethods]
impl PyScene {
    /// An empty scene: add objects with add_mesh, add_spheres, add_planes.
    #[new]
    #[allow(clippy::new_without_default)]
    fn new() -> PyScene {
        PyScene::empty()
    }

    /// Load a scene file (TOML, docs/scene-format.md). Errors in the file are a
    /// ValueError with file:line:col; a missing file a FileNotFoundError.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<PyScene> {
        let scene = py.detach(|| raywave::scene::load_scene(&path)).map_err(to_py)?;
        Ok(PyScene { scene })
    }

    /// The built-in default scene (what `raywave render` draws without a file).
    #[staticmethod]
    #[allow(clippy::should_implement_trait)]
    fn default() -> PyScene {
        PyScene { scene: raywave::scene::default_scene() }
    }

    /// A scene of one triangle mesh: vertices (V, 3) float, indices (F, 3) integer,
    /// counter-clockwise seen from the front.
    #[staticmethod]
    fn from_mesh(vertices: &Bound<'_, PyAny>, indices: &Bound<'_, PyAny>) -> PyResult<PyScene> {
        let mut s = PyScene::empty();
        s.add_mesh(vertices, indices)?;
        Ok(s)
    }

    /// A scene of spheres: centers (N, 3) float, radii (N,) float, each > 0.
    #[staticmethod]
    fn from_spheres(centers: &Bound<'_, PyAny>, radii: &Bound<'_, PyAny>) -> PyResult<PyScene> {
        let mut s = PyScene::empty();
        s.add_spheres(centers, radii)?;
        Ok(s)
    }

    /// A scene of infinite planes: points (N, 3) on them, normals (N, 3), any length > 0.
    #[staticmethod]
    fn from_planes(points: &Bound<'_, PyAny>, normals: &Bound<'_, PyAny>) -> PyResult<PyScene> {
        let mut s = PyScene::empty();
        s.add_planes(points, normals)?;
        Ok(s)
    }

    /// Add a triangle mesh; returns its index among the meshes. Object ids number the
    /// spheres first, then the planes, then the meshes.
    fn add_mesh(&mut self, vertices: &Bound<'_, PyAny>, indices: &Bound<'_, PyAny>) -> PyResult<usize> {
        let positions = vec3s(&scene_floats(vertices, "vertices", Some(3))?);
        let Ok(arr) = indices.cast::<PyUntypedArray>() else {
            return Err(PyTypeError::new_err(format!(
                "indices must be a numpy array of integers with shape (F, 3), got {}",
                type_name(indices)
            )));
        };
        let dims = arr.shape().to_vec();
        let flat: Vec<i64> = if let Ok(a) = arr.cast::<PyArrayDyn<i64>>() {
            a.try_readonly()?.as_array().iter().copied().collect()
        } else if let Ok(a) = arr.cast::<PyArrayDyn<i32>>() {
            a.try_readonly()?.as_array().iter().map(|&v| v as i64).collect()
        } else if let Ok(a) = arr.cast::<PyArrayDyn<u32>>() {
            a.try_readonly()?.as_array().iter().map(|&v| v as i64).collect()
        } else if let Ok(a) = arr.cast::<PyArrayDyn<u64>>() {
            a.try_readonly()?.as_array().iter().map(|&v| v.min(i64::MAX as u64) as i64).collect()
        } else {
            return Err(PyTypeError::new_err(format!(
                "indices has dtype {}, expected an integer type (int32, int64, uint32 or uint64)",
                arr.dtype()
            )));
        };
        if dims.len() != 2 || dims[1] != 3 {
            return Err(PyValueError::new_err(format!("indices must have shape (F, 3), got {dims:?}")));
        }
        if flat.is_empty() {
            return Err(PyValueError::new_err("indices is empty: a mesh needs at least one triangle"));
        }
        let v = positions.len() as i64;
        if let Some(i) = flat.iter().position(|&x| x < 0 || x >= v) {
            return Err(PyValueError::new_err(format!(
                "indices[{}] refers to vertex {}, but there are {v} vertices",
                i / 3,
                flat[i]
            )));
        }
        let tris = flat.chunks_exact(3).map(|t| [t[0] as u32, t[1] as u32, t[2] as u32]).collect();
        self.scene.meshes.push(Mesh::new("numpy mesh", positions, tris, 0));
        Ok(self.scene.meshes.len() - 1)
    }

    /// Add spheres; returns the index of the first among the spheres.
    fn add_spheres(&mut self, centers: &Bound<'_, PyAny>, radii: &Bound<'_, PyAny>) -> PyResult<usize> {
        let centers = vec3s(&scene_floats(centers, "centers", Some(3))?);
        let radii = scene_floats(radii, "radii", None)?;
        if centers.len() != radii.len() {
            return Err(PyValueError::new_err(format!("{} centers for {} radii", centers.len(), radii.len())));
        }
        if let Some(i) = radii.iter().position(|&r| r <= 0.0) {
            return Err(PyValueError::new_err(format!("radii[{i}] must be > 0, got {}", radii[i])));
        }
        let first = self.scene.spheres.len();
        self.scene.spheres.extend(centers.into_iter().zip(radii).map(|(center, radius)| Sphere {
            center,
            radius,
            material: 0,
        }));
        Ok(first)
    }

    /// Add infinite planes; returns the index of the first among the planes.
    fn add_planes(&mut self, points: &Bound<'_, PyAny>, normals: &Bound<'_, PyAny>) -> PyResult<usize> {
        let points = vec3s(&scene_floats(points, "points", Some(3))?);
        let normals = vec3s(&scene_floats(normals, "normals", Some(3))?);
        if points.len() != normals.len() {
            return Err(PyValueError::new_err(format!("{} points for {} normals", points.len(), normals.len())));
        }
        if let Some(i) = normals.iter().position(|n| n.length() == 0.0 || !n.length().is_finite()) {
            return Err(PyValueError::new_err(format!("normals[{i}] has no direction (length 0)")));
        }
        let first = self.scene.planes.len();
        self.scene.planes.extend(points.into_iter().zip(normals).map(|(point, n)| Plane {
            point,
            normal: n.normalize(),
            material: 0,
        }));
        Ok(first)
    }

    /// Place the camera (for render): eye, the point looked at, up, vertical field of view
    /// in degrees, image size.
    #[pyo3(signature = (eye, look_at, up=None, fov=None, width=None, height=None))]
    fn set_camera(
        &mut self,
        eye: &Bound<'_, PyAny>,
        look_at: &Bound<'_, PyAny>,
        up: Option<&Bound<'_, PyAny>>,
        fov: Option<f32>,
        width: Option<u32>,
        height: Option<u32>,
    ) -> PyResult<()> {
        let c = &mut self.scene.camera;
        let (eye, look_at) = (vec3(eye, "eye")?, vec3(look_at, "look_at")?);
        let up = match up {
            Some(u) => vec3(u, "up")?,
            None => glam::Vec3::Y,
        };
        let fov = fov.unwrap_or(c.vfov_degrees);
        if !(fov > 0.0 && fov < 180.0) {
            return Err(PyValueError::new_err(format!("fov must be in (0, 180) degrees, got {fov}")));
        }
        let view = look_at - eye;
        let side = view.cross(up).length();
        if view.length() == 0.0 || side == 0.0 || !side.is_finite() {
            return Err(PyValueError::new_err("eye, look_at and up must span a view: eye != look_at, up not along it"));
        }
        (c.eye, c.look_at, c.up, c.vfov_degrees) = (eye, look_at, up, fov);
        c.width = width.unwrap_or(c.width);
        c.height = height.unwrap_or(c.height);
        Ok(())
    }

    /// Add a point light: position, intensity in W/sr (one number or r, g, b).
    fn add_light(&mut self, position: &Bound<'_, PyAny>, intensity: &Bound<'_, PyAny>) -> PyResult<()> {
        let position = vec3(position, "position")?;
        let intensity = match intensity.extract::<f32>() {
            Ok(i) => glam::Vec3::splat(i),
            Err(_) => vec3(intensity, "intensity")?,
        };
        if intensity.min_element() < 0.0 || !intensity.is_finite() {
            return Err(PyValueError::new_err(format!("intensity must be finite and >= 0, got {intensity}")));
        }
        self.scene.lights.push(Light::point(position, intensity));
        Ok(())
    }

    /// Objects in the scene; hits' object ids run from 0 to object_count - 1.
    #[getter]
    fn object_count(&self) -> usize {
        self.scene.object_count()
    }

    #[getter]
    fn triangle_count(&self) -> usize {
        self.scene.triangle_count()
    }

    /// The image size of its camera, (width, height): what render() draws by default.
    #[getter]
    fn size(&self) -> (u32, u32) {
        (self.scene.camera.width, self.scene.camera.height)
    }

    fn __repr__(&self) -> String {
        let s = &self.scene;
        format!(
            "raywave.Scene({} spheres, {} planes, {} meshes ({} triangles), {} objects in all, {} lights)",
            s.spheres.len(),
            s.planes.len(),
            s.meshes.len(),
            s.triangle_count(),
            s.object_count(),
            s.lights.len()
        )
    }
}

/// A scene on a device, ready for batch queries.
#[pyclass(module = "raywave", name = "Tracer", frozen)]
struct PyTracer {
    tracer: raywave::Tracer,
    device: String,
    /// Device time of the last trace or occluded call's dispatches, in seconds.
    last_device_seconds: Mutex<f64>,
}

impl PyTracer {
    fn set_device_time(&self, t: std::time::Duration) {
        *self.last_device_seconds.lock().unwrap_or_else(|e| e.into_inner()) = t.as_secs_f64();
    }
}

/// Where one query's hits go: the result arrays, borrowed while the GIL is released.
struct HitsOut<'a> {
    t: &'a mut [f32],
    object: &'a mut [i32],
    prim: &'a mut [i32],
    point: &'a mut [f32],
    normal: &'a mut [f32],
    error: &'a mut [f32],
    uv: &'a mut [f32],
}

impl HitsOut<'_> {
    fn put(&mut self, first: usize, hits: &[Hit]) {
        for (k, h) in hits.iter().enumerate() {
            let i = first + k;
            let (p, n, e) = (3 * i..3 * i + 3, 3 * i..3 * i + 3, 3 * i..3 * i + 3);
            if h.object == NO_HIT {
                self.t[i] = f32::INFINITY;
                self.object[i] = -1;
                self.prim[i] = -1;
                self.point[p].fill(f32::NAN);
                self.normal[n].fill(f32::NAN);
                self.error[e].fill(f32::NAN);
                self.uv[2 * i..2 * i + 2].fill(f32::NAN);
            } else {
                self.t[i] = h.t;
                self.object[i] = h.object as i32;
                self.prim[i] = h.prim as i32;
                self.point[p].copy_from_slice(&h.point);
                self.normal[n].copy_from_slice(&h.normal);
                self.error[e].copy_from_slice(&h.error);
                self.uv[2 * i..2 * i + 2].copy_from_slice(&[h.u, h.v]);
            }
        }
    }
}

#[pymethods]
impl PyTracer {
    /// Build the scene's BVHs, upload them and compile the query kernels (the GIL is
    /// released meanwhile). device: None (the best device), an index or part of a name
    /// (raywave.devices()); precision: "f32" or "f64" (shaderFloat64 devices only);
    /// ray_origin: "error-bounds", "epsilon" or "epsilon=VALUE" (for spawn);
    /// bvh_layout: "bvh2" or "cwbvh"; backend: "compute" (raywave's BVH traversal) or
    /// "ray-query" (the driver's acceleration structures, devices with VK_KHR_ray_query);
    /// reorder: trace incoherent batches sorted (None: the device's default, on for CPU
    /// devices such as lavapipe); the results are the same either way.
    #[new]
    #[pyo3(signature = (scene, device=None, precision="f32", ray_origin="error-bounds", bvh_layout="bvh2", backend="compute", reorder=None))]
    #[allow(clippy::too_many_arguments)] // the keyword arguments Python sees
    fn new(
        py: Python<'_>,
        scene: &PyScene,
        device: Option<&Bound<'_, PyAny>>,
        precision: &str,
        ray_origin: &str,
        bvh_layout: &str,
        backend: &str,
        reorder: Option<bool>,
    ) -> PyResult<PyTracer> {
        let setting = |name: &str, e: String| PyValueError::new_err(format!("{name}: {e}"));
        let mut scene = scene.scene.clone();
        scene.settings.precision = precision.parse::<Precision>().map_err(|e| setting("precision", e))?;
        scene.settings.ray_origin = ray_origin.parse::<RayOrigin>().map_err(|e| setting("ray_origin", e))?;
        scene.settings.bvh_layout = bvh_layout.parse::<BvhLayout>().map_err(|e| setting("bvh_layout", e))?;
        scene.settings.backend = backend.parse::<Backend>().map_err(|e| setting("backend", e))?;
        let ctx = context(py, device_choice(device)?, &scene)?;
        let mut tracer = py.detach(|| raywave::Tracer::new(&ctx, &scene, BvhPreset::default())).map_err(to_py)?;
        tracer.reorder = reorder.unwrap_or(tracer.reorder);
        Ok(PyTracer { tracer, device: ctx.info().name.clone(), last_device_seconds: Mutex::new(0.0) })
    }

    /// The closest hit of each ray: origins and directions are float32 arrays of shape
    /// (N, 3), C-contiguous (directions need not be unit: t is in units of their
    /// length); tmin and tmax a number or a float32 array of shape (N,). Returns a dict
    /// of arrays: t (N,), object (N,) int32, prim (N,) int32, point, normal, error
    /// (N, 3) float32, uv (N, 2) float32; a miss has t = inf, object = prim = -1 and NaN
    /// in the others. progress(done, total) is called after each 2^20 rays.
    #[pyo3(signature = (origins, directions, tmin=None, tmax=None, progress=None))]
    fn trace<'py>(
        &self,
        py: Python<'py>,
        origins: &Bound<'py, PyAny>,
        directions: &Bound<'py, PyAny>,
        tmin: Option<&Bound<'py, PyAny>>,
        tmax: Option<&Bound<'py, PyAny>>,
        progress: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let rays = Rays::read(origins, directions, tmin, tmax)?;
        let n = rays.n;
        let t = PyArray1::<f32>::zeros(py, n, false);
        let object = PyArray1::<i32>::zeros(py, n, false);
        let prim = PyArray1::<i32>::zeros(py, n, false);
        let point = PyArray2::<f32>::zeros(py, [n, 3], false);
        let normal = PyArray2::<f32>::zeros(py, [n, 3], false);
        let error = PyArray2::<f32>::zeros(py, [n, 3], false);
        let uv = PyArray2::<f32>::zeros(py, [n, 2], false);
        {
            let (mut t_w, mut o_w, mut p_w) = (t.readwrite(), object.readwrite(), prim.readwrite());
            let (mut pt_w, mut n_w, mut e_w, mut uv_w) =
                (point.readwrite(), normal.readwrite(), error.readwrite(), uv.readwrite());
            let mut out = HitsOut {
                t: t_w.as_slice_mut()?,
                object: o_w.as_slice_mut()?,
                prim: p_w.as_slice_mut()?,
                point: pt_w.as_slice_mut()?,
                normal: n_w.as_slice_mut()?,
                error: e_w.as_slice_mut()?,
                uv: uv_w.as_slice_mut()?,
            };
            let src = rays.slices()?;
            let tracer = &self.tracer;
            let mut device = std::time::Duration::ZERO;
            in_chunks(py, n, progress, |range| {
                let first = range.start;
                device += tracer.trace_with(
                    range.len(),
                    |r, dst| src.fill(first + r.start, dst),
                    |r, hits| out.put(first + r.start, hits),
                )?;
                Ok(())
            })?;
            self.set_device_time(device);
        }
        let dict = PyDict::new(py);
        dict.set_item("t", t)?;
        dict.set_item("object", object)?;
        dict.set_item("prim", prim)?;
        dict.set_item("point", point)?;
        dict.set_item("normal", normal)?;
        dict.set_item("error", error)?;
        dict.set_item("uv", uv)?;
        Ok(dict)
    }

    /// Whether anything blocks each ray within (tmin, tmax) (any hit, faster than
    /// trace): a bool array of shape (N,). Arguments as for trace.
    #[pyo3(signature = (origins, directions, tmin=None, tmax=None, progress=None))]
    fn occluded<'py>(
        &self,
        py: Python<'py>,
        origins: &Bound<'py, PyAny>,
        directions: &Bound<'py, PyAny>,
        tmin: Option<&Bound<'py, PyAny>>,
        tmax: Option<&Bound<'py, PyAny>>,
        progress: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<bool>>> {
        let rays = Rays::read(origins, directions, tmin, tmax)?;
        let n = rays.n;
        let blocked = PyArray1::<bool>::zeros(py, n, false);
        {
            let mut w = blocked.readwrite();
            let out = w.as_slice_mut()?;
            let src = rays.slices()?;
            let tracer = &self.tracer;
            let mut device = std::time::Duration::ZERO;
            in_chunks(py, n, progress, |range| {
                let first = range.start;
                device += tracer.occluded_with(
                    range.len(),
                    |r, dst| src.fill(first + r.start, dst),
                    |r, words| {
                        for (k, &w) in words.iter().enumerate() {
                            out[first + r.start + k] = w != 0;
                        }
                    },
                )?;
                Ok(())
            })?;
            self.set_device_time(device);
        }
        Ok(blocked)
    }

    /// The rays the renderer would spawn from `hits` (a dict from trace) under the
    /// tracer's ray_origin strategy, computed on the device by the shade stage's WGSL:
    /// towards `directions` (N, 3) (to infinity), or towards `points` (N, 3) (t = 1 at
    /// the point, stopping short of it); exactly one of the two. Returns a dict origins,
    /// directions (N, 3), tmin, tmax (N,) that trace and occluded take; a miss spawns an
    /// empty ray (tmin 1 > tmax 0).
    #[pyo3(signature = (hits, directions=None, points=None))]
    fn spawn<'py>(
        &self,
        py: Python<'py>,
        hits: &Bound<'py, PyDict>,
        directions: Option<&Bound<'py, PyAny>>,
        points: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let item = |key: &str| -> PyResult<Bound<'py, PyAny>> {
            hits.get_item(key)?.ok_or_else(|| {
                PyValueError::new_err(format!("hits has no \"{key}\": pass the dict that trace returned"))
            })
        };
        let object = strict_array::<i32>(&item("object")?, "hits[\"object\"]", "int32", None)?;
        let point = strict_array::<f32>(&item("point")?, "hits[\"point\"]", "float32", Some(3))?;
        let normal = strict_array::<f32>(&item("normal")?, "hits[\"normal\"]", "float32", Some(3))?;
        let error = strict_array::<f32>(&item("error")?, "hits[\"error\"]", "float32", Some(3))?;
        let (object, point, normal, error) =
            (object.as_slice()?, point.as_slice()?, normal.as_slice()?, error.as_slice()?);
        let n = object.len();
        for (name, a) in [("point", point), ("normal", normal), ("error", error)] {
            if a.len() != 3 * n {
                return Err(PyValueError::new_err(format!(
                    "hits[\"{name}\"] has {} rows for {n} objects",
                    a.len() / 3
                )));
            }
        }
        let (targets, is_point) = match (directions.filter(|d| !d.is_none()), points.filter(|p| !p.is_none())) {
            (Some(d), None) => (strict_array::<f32>(d, "directions", "float32", Some(3))?, false),
            (None, Some(p)) => (strict_array::<f32>(p, "points", "float32", Some(3))?, true),
            _ => return Err(PyValueError::new_err("give exactly one of directions= and points=")),
        };
        let to = targets.as_slice()?;
        let name = if is_point { "points" } else { "directions" };
        if to.len() != 3 * n {
            return Err(PyValueError::new_err(format!("{} {name} for {n} hits: give one per hit", to.len() / 3)));
        }
        no_nan(to, name, 3)?;
        let mut hit_list = Vec::with_capacity(n);
        for (i, &id) in object.iter().enumerate() {
            if id < -1 {
                return Err(PyValueError::new_err(format!(
                    "hits[\"object\"][{i}] is {id}: -1 (a miss) or an object id"
                )));
            }
            let r = 3 * i..3 * i + 3;
            let mut h = Hit { object: if id < 0 { NO_HIT } else { id as u32 }, ..Default::default() };
            if id >= 0 {
                for (name, a) in [("point", point), ("normal", normal), ("error", error)] {
                    if a[r.clone()].iter().any(|v| v.is_nan()) {
                        return Err(PyValueError::new_err(format!("hits[\"{name}\"][{i}] is NaN on a hit")));
                    }
                }
                h.point.copy_from_slice(&point[r.clone()]);
                h.normal.copy_from_slice(&normal[r.clone()]);
                h.error.copy_from_slice(&error[r.clone()]);
            }
            hit_list.push(h);
        }
        let goals: Vec<SpawnTo> = to
            .chunks_exact(3)
            .map(|c| if is_point { SpawnTo::Point([c[0], c[1], c[2]]) } else { SpawnTo::Direction([c[0], c[1], c[2]]) })
            .collect();
        let tracer = &self.tracer;
        let rays = py.detach(|| tracer.spawn(&hit_list, &goals)).map_err(to_py)?;
        let origins = PyArray2::<f32>::zeros(py, [n, 3], false);
        let dirs = PyArray2::<f32>::zeros(py, [n, 3], false);
        let tmin = PyArray1::<f32>::zeros(py, n, false);
        let tmax = PyArray1::<f32>::zeros(py, n, false);
        {
            let (mut o, mut d, mut lo, mut hi) =
                (origins.readwrite(), dirs.readwrite(), tmin.readwrite(), tmax.readwrite());
            let (o, d, lo, hi) = (o.as_slice_mut()?, d.as_slice_mut()?, lo.as_slice_mut()?, hi.as_slice_mut()?);
            for (i, r) in rays.iter().enumerate() {
                o[3 * i..3 * i + 3].copy_from_slice(&r.origin);
                d[3 * i..3 * i + 3].copy_from_slice(&r.dir);
                lo[i] = r.tmin;
                hi[i] = r.tmax;
            }
        }
        let dict = PyDict::new(py);
        dict.set_item("origins", origins)?;
        dict.set_item("directions", dirs)?;
        dict.set_item("tmin", tmin)?;
        dict.set_item("tmax", tmax)?;
        Ok(dict)
    }

    /// Seconds the device spent in the last trace or occluded call's dispatches (the
    /// rest of the call's time is argument checks, conversion and transfers).
    #[getter]
    fn last_device_seconds(&self) -> f64 {
        *self.last_device_seconds.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Seconds the host spent sorting the last trace or occluded call's rays (0 when
    /// they were traced in the given order).
    #[getter]
    fn last_reorder_seconds(&self) -> f64 {
        self.tracer.reorder_time().as_secs_f64()
    }

    /// Whether the last trace or occluded call traced its rays sorted: reorder on and
    /// the rays not coherent already (camera rows are left in their order).
    #[getter]
    fn last_reordered(&self) -> bool {
        self.tracer.reordered()
    }

    /// Whether this tracer sorts incoherent batches.
    #[getter]
    fn reorder(&self) -> bool {
        self.tracer.reorder
    }

    /// The device's name.
    #[getter]
    fn device(&self) -> &str {
        &self.device
    }

    /// Seconds the BVH build took.
    #[getter]
    fn bvh_build_seconds(&self) -> f64 {
        self.tracer.bvh_build.as_secs_f64()
    }

    /// Seconds composing, translating (naga) and creating the query pipelines took.
    #[getter]
    fn compile_seconds(&self) -> f64 {
        self.tracer.compile.total().as_secs_f64()
    }

    /// Device bytes of the scene's buffers.
    #[getter]
    fn scene_bytes(&self) -> u64 {
        self.tracer.scene_bytes()
    }

    fn __repr__(&self) -> String {
        format!("raywave.Tracer(on \"{}\", {} scene bytes)", self.device, self.tracer.scene_bytes())
    }
}

/// The progress callback of the render in flight, and the first error it raised: the
/// renderer reports progress through a plain function, so one render with a callback
/// runs at a time (`RENDER_LOCK`).
static RENDER_PROGRESS: Mutex<Option<(Py<PyAny>, Option<PyErr>)>> = Mutex::new(None);
static RENDER_LOCK: Mutex<()> = Mutex::new(());

fn render_progress(done: u64, total: u64) {
    Python::attach(|py| {
        let mut slot = RENDER_PROGRESS.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((cb, err @ None)) = slot.as_mut() {
            if let Err(e) = py.check_signals().and_then(|_| cb.call1(py, (done, total)).map(|_| ())) {
                *err = Some(e);
            }
        }
    });
}

/// The render options of `render` and `Renderer.render`: the scene's, overridden.
fn render_options(
    scene: &Scene,
    spp: Option<u32>,
    width: Option<u32>,
    height: Option<u32>,
    seed: Option<u32>,
    max_depth: Option<u32>,
    tile: Option<(u32, u32, u32, u32)>,
) -> PyResult<RenderOptions> {
    let mut options = RenderOptions::from_scene(scene);
    options.spp = spp.unwrap_or(options.spp);
    options.width = width.unwrap_or(options.width);
    options.height = height.unwrap_or(options.height);
    options.seed = seed.unwrap_or(options.seed);
    options.max_depth = max_depth.unwrap_or(options.max_depth);
    options.region = tile.map(|(x, y, width, height)| Region { x, y, width, height });
    options.check().map_err(to_py)?;
    Ok(options)
}

/// An image as an array of shape (height, width, 3), float32.
fn image_array(py: Python<'_>, image: raywave::output::Image) -> PyResult<Bound<'_, PyAny>> {
    let (w, h) = (image.width as usize, image.height as usize);
    let flat: Vec<f32> = image.pixels.into_iter().flatten().collect();
    Ok(PyArray1::from_vec(py, flat).reshape([h, w, 3])?.into_any())
}

/// Render a scene to a linear-radiance image: an array of shape (height, width, 3),
/// float32, rows top to bottom. spp, width, height, seed and max_depth default to the
/// scene's. tile=(x, y, w, h) renders only that part of the width x height image, an
/// array of shape (h, w, 3) equal bit for bit to those pixels of the whole render.
/// progress(done, total) is called after each sample pass of each tile
/// (a KeyboardInterrupt or an exception in it is raised when the render ends).
#[pyfunction]
#[pyo3(signature = (scene, spp=None, width=None, height=None, seed=None, max_depth=None, device=None, progress=None, tile=None))]
#[allow(clippy::too_many_arguments)]
fn render<'py>(
    py: Python<'py>,
    scene: &PyScene,
    spp: Option<u32>,
    width: Option<u32>,
    height: Option<u32>,
    seed: Option<u32>,
    max_depth: Option<u32>,
    device: Option<&Bound<'py, PyAny>>,
    progress: Option<Py<PyAny>>,
    tile: Option<(u32, u32, u32, u32)>,
) -> PyResult<Bound<'py, PyAny>> {
    let scene = &scene.scene;
    let mut options = render_options(scene, spp, width, height, seed, max_depth, tile)?;
    let ctx = context(py, device_choice(device)?, scene)?;
    let with_progress = progress.is_some();
    if with_progress {
        options.progress = Some(render_progress);
    }
    let (result, callback_error) = py.detach(move || {
        let _one_at_a_time = with_progress.then(|| RENDER_LOCK.lock().unwrap_or_else(|e| e.into_inner()));
        if let Some(cb) = progress {
            *RENDER_PROGRESS.lock().unwrap_or_else(|e| e.into_inner()) = Some((cb, None));
        }
        let result = Renderer::new(&ctx, scene, options.preset).and_then(|mut r| r.render(&options));
        let slot = RENDER_PROGRESS.lock().unwrap_or_else(|e| e.into_inner()).take();
        (result, slot.and_then(|(_, e)| e))
    });
    let (image, _stats) = result.map_err(to_py)?;
    if let Some(e) = callback_error {
        return Err(e);
    }
    image_array(py, image)
}

/// A scene on a device with its render kernels, for many renders (tiles, frames) without
/// building, uploading and compiling again.
#[pyclass(module = "raywave", name = "Renderer", frozen)]
struct PyRenderer {
    renderer: Mutex<Renderer>,
    scene: Scene,
}

#[pymethods]
impl PyRenderer {
    /// Build the scene's BVHs, upload them and compile the render kernels (the GIL is
    /// released meanwhile); device as for Tracer.
    #[new]
    #[pyo3(signature = (scene, device=None))]
    fn new(py: Python<'_>, scene: &PyScene, device: Option<&Bound<'_, PyAny>>) -> PyResult<PyRenderer> {
        let ctx = context(py, device_choice(device)?, &scene.scene)?;
        let scene = scene.scene.clone();
        let renderer = py.detach(|| Renderer::new(&ctx, &scene, BvhPreset::default())).map_err(to_py)?;
        Ok(PyRenderer { renderer: Mutex::new(renderer), scene })
    }

    /// As raywave.render(scene, ...), on this renderer's device and kernels.
    #[pyo3(signature = (spp=None, width=None, height=None, seed=None, max_depth=None, tile=None))]
    #[allow(clippy::too_many_arguments)]
    fn render<'py>(
        &self,
        py: Python<'py>,
        spp: Option<u32>,
        width: Option<u32>,
        height: Option<u32>,
        seed: Option<u32>,
        max_depth: Option<u32>,
        tile: Option<(u32, u32, u32, u32)>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let options = render_options(&self.scene, spp, width, height, seed, max_depth, tile)?;
        let result = py.detach(|| self.renderer.lock().unwrap_or_else(|e| e.into_inner()).render(&options));
        image_array(py, result.map_err(to_py)?.0)
    }

    /// The key `raywave render --tile` writes into its parts for these settings (16 hex
    /// digits): a hash of the scene, the settings that decide pixels and the seed.
    #[pyo3(signature = (spp=None, width=None, height=None, seed=None, max_depth=None))]
    fn key(
        &self,
        spp: Option<u32>,
        width: Option<u32>,
        height: Option<u32>,
        seed: Option<u32>,
        max_depth: Option<u32>,
    ) -> PyResult<String> {
        let options = render_options(&self.scene, spp, width, height, seed, max_depth, None)?;
        Ok(format!("{:016x}", options.work_key(&self.scene)))
    }
}

/// Write an image (an array of shape (height, width, 3), float32, linear radiance) as
/// `raywave render -o` writes it, byte for byte: .png (sRGB 8-bit; tonemap "clamp" or
/// "filmic") or .exr (linear f32), through a temporary file and a rename.
#[pyfunction]
#[pyo3(signature = (image, path, tonemap="clamp"))]
fn save(py: Python<'_>, image: PyReadonlyArray3<'_, f32>, path: PathBuf, tonemap: &str) -> PyResult<()> {
    let tone = match tonemap {
        "clamp" => raywave::output::ToneMap::Clamp,
        "filmic" => raywave::output::ToneMap::Filmic,
        _ => return Err(PyValueError::new_err(format!("tonemap must be \"clamp\" or \"filmic\", got {tonemap:?}"))),
    };
    let a = image.as_array();
    let dims = a.shape().to_vec();
    if dims[2] != 3 {
        return Err(PyValueError::new_err(format!("image must have shape (height, width, 3), got {dims:?}")));
    }
    let pixels: Vec<[f32; 3]> =
        a.outer_iter().flat_map(|row| row.outer_iter().map(|p| [p[0], p[1], p[2]]).collect::<Vec<_>>()).collect();
    let image = raywave::output::Image { width: dims[1] as u32, height: dims[0] as u32, pixels };
    py.detach(|| raywave::output::save_with(&image, &path, tone)).map_err(to_py)
}

/// The Vulkan devices there are, in the order device= indexes them.
#[pyfunction]
fn devices(py: Python<'_>) -> PyResult<Vec<Bound<'_, PyDict>>> {
    let list = py.detach(raywave::gpu::list_devices).map_err(to_py)?;
    list.iter()
        .map(|d| {
            let dict = PyDict::new(py);
            dict.set_item("index", d.index)?;
            dict.set_item("name", &d.name)?;
            dict.set_item("type", d.type_name())?;
            dict.set_item("vulkan", d.api_version_string())?;
            dict.set_item("driver", &d.driver)?;
            dict.set_item("usable", d.usable)?;
            dict.set_item("ray_query", d.ray_query)?;
            Ok(dict)
        })
        .collect()
}

/// Errors the Khronos validation layer reported so far (RAYWAVE_VALIDATION=1 enables it).
#[pyfunction]
fn validation_error_count() -> u32 {
    raywave::gpu::validation_error_count()
}

#[pymodule]
fn _raywave(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<PyScene>()?;
    m.add_class::<PyTracer>()?;
    m.add_class::<PyRenderer>()?;
    m.add_function(wrap_pyfunction!(save, m)?)?;
    m.add_function(wrap_pyfunction!(render, m)?)?;
    m.add_function(wrap_pyfunction!(devices, m)?)?;
    m.add_function(wrap_pyfunction!(validation_error_count, m)?)?;
    Ok(())
}
