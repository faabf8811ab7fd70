"""raywave: batch ray queries on numpy arrays and renders to arrays, on Vulkan compute shaders.

    import numpy as np, raywave
    scene = raywave.Scene.load("scenes/spheres.toml")
    tracer = raywave.Tracer(scene)
    hits = tracer.trace(origins, directions)      # float32 arrays of shape (N, 3)
    hits["t"], hits["object"], hits["normal"]      # inf / -1 / NaN on a miss
    blocked = tracer.occluded(origins, directions, tmax=1.0)
    image = raywave.render(scene, spp=4)           # (H, W, 3) float32, linear radiance

See the README's "Python" section and docs/python.md.
"""

from ._raywave import Renderer, Scene, Tracer, __version__, devices, render, save, validation_error_count

__all__ = ["Scene", "Tracer", "Renderer", "render", "save", "devices", "validation_error_count", "__version__"]
