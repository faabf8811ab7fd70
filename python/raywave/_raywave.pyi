"""Type stubs of raywave's extension module (python/src/lib.rs)."""

from os import PathLike
from typing import Callable, Dict, List, Optional, Sequence, Tuple, Union, final

import numpy as np
import numpy.typing as npt

__version__: str
__all__ = ["Renderer", "Scene", "Tracer", "__version__", "devices", "render", "save", "validation_error_count"]

_Progress = Callable[[int, int], object]
"""Called as progress(done, total) between chunks of work."""

_FloatArray = npt.NDArray[np.float32]
_Limit = Union[float, npt.NDArray[np.float32]]
_Vec3 = Sequence[float]
_Tile = Tuple[int, int, int, int]

@final
class Scene:
    """A scene: spheres, planes and triangle meshes (and, from a TOML file, every shape,
    material and light of docs/scene-format.md).

    Object ids (hits["object"]) number the spheres first, then the planes, then the
    meshes, each in the order added (for a file: docs/query.md)."""

    def __init__(self) -> None:
        """An empty scene: one grey diffuse material, no lights, the default camera."""
    @staticmethod
    def load(path: Union[str, PathLike[str]]) -> Scene:
        """Load a TOML scene file. ValueError (with file:line:col) for errors in it,
        FileNotFoundError when it is not there."""
    @staticmethod
    def default() -> Scene:
        """The built-in default scene (`raywave render` without a file)."""
    @staticmethod
    def from_mesh(vertices: npt.ArrayLike, indices: npt.ArrayLike) -> Scene:
        """One triangle mesh: vertices (V, 3) float32 or float64, indices (F, 3) of an
        integer dtype, counter-clockwise seen from the front."""
    @staticmethod
    def from_spheres(centers: npt.ArrayLike, radii: npt.ArrayLike) -> Scene:
        """Spheres: centers (N, 3), radii (N,) > 0, float32 or float64."""
    @staticmethod
    def from_planes(points: npt.ArrayLike, normals: npt.ArrayLike) -> Scene:
        """Infinite planes: a point on each (N, 3) and its normal (N, 3), any length > 0."""
    def add_mesh(self, vertices: npt.ArrayLike, indices: npt.ArrayLike) -> int:
        """Add a mesh; returns its index among the meshes."""
    def add_spheres(self, centers: npt.ArrayLike, radii: npt.ArrayLike) -> int:
        """Add spheres; returns the index of the first among the spheres."""
    def add_planes(self, points: npt.ArrayLike, normals: npt.ArrayLike) -> int:
        """Add planes; returns the index of the first among the planes."""
    def set_camera(
        self,
        eye: _Vec3,
        look_at: _Vec3,
        up: Optional[_Vec3] = None,
        fov: Optional[float] = None,
        width: Optional[int] = None,
        height: Optional[int] = None,
    ) -> None:
        """Place the camera render() uses: vertical field of view in degrees."""
    def add_light(self, position: _Vec3, intensity: Union[float, _Vec3]) -> None:
        """Add a point light of intensity in W/sr (one number or r, g, b)."""
    @property
    def object_count(self) -> int: ...
    @property
    def triangle_count(self) -> int: ...
    @property
    def size(self) -> Tuple[int, int]:
        """The image size of its camera, (width, height)."""

@final
class Tracer:
    """A scene on a Vulkan device with its query kernels (BVH built, uploaded and
    compiled at construction, with the GIL released)."""

    def __new__(
        cls,
        scene: Scene,
        device: Union[None, int, str] = None,
        precision: str = "f32",
        ray_origin: str = "error-bounds",
        bvh_layout: str = "bvh2",
        backend: str = "compute",
        reorder: Optional[bool] = None,
    ) -> Tracer:
        """device: None (the best), an index or part of a name (raywave.devices());
        precision "f32" or "f64" (devices with shaderFloat64); ray_origin
        "error-bounds", "epsilon" or "epsilon=VALUE" (how spawn() leaves surfaces);
        bvh_layout "bvh2" or "cwbvh"; backend "compute" (raywave's BVH traversal) or
        "ray-query" (the driver's acceleration structures: devices whose
        raywave.devices() entry has ray_query True); reorder: trace incoherent
        batches sorted by where the rays enter and leave the scene (None: the
        device's default, on for CPU devices); the results are the same either way."""
    def trace(
        self,
        origins: _FloatArray,
        directions: _FloatArray,
        tmin: Optional[_Limit] = None,
        tmax: Optional[_Limit] = None,
        progress: Optional[_Progress] = None,
    ) -> Dict[str, np.ndarray]:
        """Closest hits. origins, directions: float32 (N, 3), C-contiguous, no NaN
        (directions need not be unit: t is in units of their length); tmin, tmax: a
        number or float32 (N,), None meaning 0 and inf. Returns t (N,) float32, object (N,) int32, prim (N,)
        int32 (triangle index in its mesh, else 0), point, normal, error (N, 3) float32
        (error: a conservative bound on the point's floating-point error), uv (N, 2)
        float32 (barycentrics on triangles, 0 on planes). A miss: t inf, object and prim -1, NaN in
        the rest. TypeError for a wrong dtype, ValueError for a wrong shape, a
        non-contiguous array or a NaN."""
    def occluded(
        self,
        origins: _FloatArray,
        directions: _FloatArray,
        tmin: Optional[_Limit] = None,
        tmax: Optional[_Limit] = None,
        progress: Optional[_Progress] = None,
    ) -> npt.NDArray[np.bool_]:
        """Any hit: whether something blocks each ray within (tmin, tmax)."""
    def spawn(
        self,
        hits: Dict[str, np.ndarray],
        directions: Optional[_FloatArray] = None,
        points: Optional[_FloatArray] = None,
    ) -> Dict[str, np.ndarray]:
        """The rays the renderer spawns from trace()'s hits, towards directions (to
        infinity) or points (t = 1 there, stopping short): exactly one of the two.
        Returns origins, directions (N, 3), tmin, tmax (N,); a miss gives an empty ray
        (tmin 1 > tmax 0)."""
    @property
    def last_device_seconds(self) -> float:
        """Device time of the last trace/occluded call's dispatches, in seconds."""
    @property
    def last_reorder_seconds(self) -> float:
        """Host time spent sorting the last trace/occluded call's rays, in seconds."""
    @property
    def last_reordered(self) -> bool:
        """Whether the last trace/occluded call traced its rays sorted."""
    @property
    def reorder(self) -> bool: ...
    @property
    def device(self) -> str: ...
    @property
    def bvh_build_seconds(self) -> float: ...
    @property
    def compile_seconds(self) -> float: ...
    @property
    def scene_bytes(self) -> int: ...

def render(
    scene: Scene,
    spp: Optional[int] = None,
    width: Optional[int] = None,
    height: Optional[int] = None,
    seed: Optional[int] = None,
    max_depth: Optional[int] = None,
    device: Union[None, int, str] = None,
    progress: Optional[_Progress] = None,
    tile: Optional[_Tile] = None,
) -> npt.NDArray[np.float32]:
    """Render to linear radiance, shape (height, width, 3) float32, rows top to bottom;
    settings default to the scene's. progress(done, total) after each sample pass.
    tile=(x, y, w, h): only that part of the image, (h, w, 3), bit for bit as in the whole."""

@final
class Renderer:
    """A scene on a Vulkan device with its render kernels, for many renders (tiles,
    frames) without building and compiling again."""

    def __new__(cls, scene: Scene, device: Union[None, int, str] = None) -> Renderer: ...
    def render(
        self,
        spp: Optional[int] = None,
        width: Optional[int] = None,
        height: Optional[int] = None,
        seed: Optional[int] = None,
        max_depth: Optional[int] = None,
        tile: Optional[_Tile] = None,
    ) -> npt.NDArray[np.float32]:
        """As render(scene, ...), on this renderer's device and kernels."""
    def key(
        self,
        spp: Optional[int] = None,
        width: Optional[int] = None,
        height: Optional[int] = None,
        seed: Optional[int] = None,
        max_depth: Optional[int] = None,
    ) -> str:
        """The key `raywave render --tile` writes into its parts for these settings."""

def save(image: npt.NDArray[np.float32], path: Union[str, PathLike[str]], tonemap: str = "clamp") -> None:
    """Write an image as `raywave render -o` writes it (.png or .exr), atomically."""

def devices() -> List[Dict[str, object]]:
    """The Vulkan devices, in the order device= indexes them: index, name, type, vulkan,
    driver, usable, ray_query (whether backend="ray-query" runs on it)."""

def validation_error_count() -> int:
    """Errors the Khronos validation layer reported (RAYWAVE_VALIDATION=1 enables it)."""
