"""Load a scene description into Mitsuba and render stereo frames.

Only this module (with :mod:`renderer.variant`) imports mitsuba. Per frame only
the projector pose and the vertices of a moving board change: both are
updated through ``mi.traverse`` (no re-parsing, no recompilation).

A moving rig is rendered by moving the world instead (:meth:`MitsubaStereo.set_meshes`):
the cameras, ports, projector and lights stay where the scene description put
them (the rig at ``rig_pose``) and every target's vertices are moved by
``T_W_L0 @ inv(T_W_L(t))``. That is exact: the water is a homogeneous infinite
medium and the ambient light a constant, so neither notices the change of
frame; one update per frame rebuilds the acceleration structure once.
"""
from __future__ import annotations

import numpy as np

from renderer.variant import active_variant, set_variant

MAX_SAMPLES_PER_PASS = 2 ** 32 - 1
"""Most samples (pixels x spp) one ``mi.render`` call may take: Mitsuba refuses a
larger wavefront unless spp divides evenly into its own passes."""


def spp_passes(spp: int, pixels: int, max_samples: int = MAX_SAMPLES_PER_PASS) -> list[int]:
    """Split ``spp`` samples per pixel into passes of at most ``max_samples`` samples each.

    Returns the spp of each pass (as equal as possible, summing to ``spp``);
    one pass when ``pixels * spp <= max_samples``. A pass has at least 1 spp.
    (The independent sampler's split; :func:`sampler_passes` for the others.)
    """
    return [n for n, _ in sampler_passes("independent", spp, pixels, max_samples)]


def sampler_passes(requested: str, spp: int, pixels: int, max_samples: int = MAX_SAMPLES_PER_PASS) -> list[tuple[int, str]]:
    """``[(spp, Mitsuba sampler), ...]`` of the passes of a render of ``pixels`` x ``spp`` samples
    with ``render.sampler`` = ``requested`` (:func:`scenes.samplers.split_passes`: each pass's count
    is one its sampler keeps; a stratified split has equal passes)."""
    from scenes.samplers import split_passes

    spp, pixels, max_samples = int(spp), int(pixels), int(max_samples)
    if spp < 1 or pixels < 1 or max_samples < 1:
        raise ValueError(f"spp_passes: spp, pixels and max_samples must be >= 1, got {spp}, {pixels}, {max_samples}")
    return split_passes(requested, spp, max(1, max_samples // pixels))


def pass_seed(seed: int, k: int) -> int:
    """Mitsuba seed (uint32) of pass ``k`` of a render seeded ``seed`` (pass 0: ``seed`` itself,
    so a one-pass render is what it always was)."""
    return int(seed) if k == 0 else int(np.random.SeedSequence([int(seed), int(k)]).generate_state(1)[0])


def requested_sampler(scene_dict: dict) -> tuple[str, str]:
    """``(render.sampler, the Mitsuba sampler the cameras are loaded with)`` of a scene dict of
    :func:`renderer.scene_builder.build_scene_dict` (the cameras' sampler ``type``, ``auto``
    included, and :func:`scenes.samplers.sampler_for` of it at its ``sample_count``)."""
    from scenes.samplers import sampler_for

    for name in ("left", "right"):
        c = scene_dict.get(name)
        if isinstance(c, dict) and isinstance(c.get("sampler"), dict):
            kind = str(c["sampler"].get("type", "independent"))
            return kind, sampler_for(kind, int(c["sampler"].get("sample_count", 4)))
    return "independent", "independent"


def materialise(d, mi):
    """Turn the placeholders of :func:`renderer.scene_builder.build_scene_dict`
    into Mitsuba objects (returns a new dict; ``d`` is not modified).

    A sampler (``{"type": ..., "sample_count": n}``) becomes the one
    :func:`scenes.samplers.sampler_for` picks for ``n`` (``auto`` resolved)."""
    import drjit as dr

    from scenes.samplers import SAMPLERS, sampler_for

    if isinstance(d, dict):
        if d.get("type") in SAMPLERS and "sample_count" in d:
            return {**d, "type": sampler_for(d["type"], int(d["sample_count"]))}
        if d.get("type") == "mesh_arrays":
            v = np.asarray(d["vertices"], np.float32)
            f = np.asarray(d["faces"], np.uint32)
            uv = d.get("uv")
            props = mi.Properties()
            props["bsdf"] = mi.load_dict(materialise(d["bsdf"], mi))
            mesh = mi.Mesh("target", len(v), len(f), props=props, has_vertex_texcoords=uv is not None)
            params = mi.traverse(mesh)
            params["vertex_positions"] = dr.ravel(mi.TensorXf(v))
            params["faces"] = dr.ravel(mi.TensorXu(f))
            if uv is not None:
                uv = np.asarray(uv, np.float32)
                if uv.shape != (len(v), 2):
                    raise ValueError(f"mesh_arrays 'uv' must be ({len(v)}, 2), got {uv.shape}")
                params["vertex_texcoords"] = dr.ravel(mi.TensorXf(uv))
            params.update()
            return mesh
        out = {}
        for k, v in d.items():
            if k == "to_world":
                out[k] = mi.ScalarTransform4f(np.asarray(v, float).tolist())
            elif k == "type" and v == "hdrfilm":
                out[k] = v
                out["pixel_format"] = "luminance" if mi.variant().endswith("mono") else "rgb"
            elif k == "data" and d.get("type") == "bitmap":
                out["bitmap"] = mi.Bitmap(np.ascontiguousarray(v, np.float32)[..., None])
            else:
                out[k] = materialise(v, mi)
        return out
    return d


class MitsubaStereo:
    """A loaded stereo scene: render left/right radiance for a laser pose
    (and a moving board's vertices).

    Parameters
    ----------
    scene_dict : dict from :func:`renderer.scene_builder.build_scene_dict`.
    variant, threads : see :func:`renderer.variant.set_variant`.
    """

    def __init__(self, scene_dict: dict, variant: str = "auto", threads: int = 0):
        self.mi = mi = set_variant(variant, threads)
        self.variant = active_variant()
        from renderer import sheet_volpath

        if self.variant.startswith("scalar"):
            # sheet_volpath is a Dr.Jit (JIT-variant) integrator: the scalar fallback keeps volpath
            scene_dict = sheet_volpath.scalar_fallback(scene_dict)
        else:
            sheet_volpath.register()
        self.sampler_kind, self._loaded_sampler = requested_sampler(scene_dict)
        """``render.sampler`` (``auto`` included): each render call picks its Mitsuba sampler from it."""
        self._scene_dict = scene_dict
        self.scene = mi.load_dict(materialise(scene_dict, mi))
        self.params = mi.traverse(self.scene)
        self._sensors = {s.id(): s for s in self.scene.sensors()}
        self._sensor_copies: dict = {}
        self._laser_key = "laser.to_world"
        self.has_laser = self._laser_key in self.params
        self.batch = self._batch_sensor(scene_dict)

    def _batch_sensor(self, scene_dict: dict):
        """Both cameras as one Mitsuba ``batch`` sensor (film: left | right side by side),
        or None when the two films differ in size or either camera is missing."""
        cams = [scene_dict.get(n) for n in ("left", "right")]
        if any(not isinstance(c, dict) or "film" not in c or "sampler" not in c for c in cams):
            return None
        films = [(c["film"].get("width"), c["film"].get("height")) for c in cams]
        if films[0] != films[1] or cams[0]["sampler"] != cams[1]["sampler"] or cams[0]["film"] != cams[1]["film"]:
            return None
        d = {"type": "batch", "sampler": cams[0]["sampler"],
             "film": dict(cams[0]["film"], width=2 * films[0][0])}
        for name, c in zip(("left", "right"), cams):
            d[name] = {k: v for k, v in c.items() if k not in ("film", "sampler")}
        try:
            batch = self.mi.load_dict(materialise(d, self.mi))
        except Exception:  # a sensor plugin the batch sensor cannot hold: render the cameras one by one
            return None
        self._batch_dict = d
        return batch

    def _sensor_for(self, sensor, sampler: str):
        """``sensor`` (a camera's, or the batch sensor) with Mitsuba sampler ``sampler``: the sensor
        itself when its sampler is that one, else a copy loaded from the scene dict (cached)."""
        if sampler == self._loaded_sampler:
            return sensor
        key = ("batch" if sensor is self.batch else sensor.id(), sampler)
        if key not in self._sensor_copies:
            d = self._batch_dict if sensor is self.batch else self._scene_dict[sensor.id()]
            d = {**d, "sampler": {"type": sampler, "sample_count": 1 if sampler == "independent" else 4}}
            if sensor is not self.batch:
                d["id"] = sensor.id()
            self._sensor_copies[key] = self.mi.load_dict(materialise(d, self.mi))
        return self._sensor_copies[key]

    def passes(self, sensor, spp: int, max_samples_per_pass: int = MAX_SAMPLES_PER_PASS) -> list[tuple[int, str]]:
        """``[(spp, Mitsuba sampler), ...]`` of a render of ``sensor`` at ``spp`` (:func:`sampler_passes`)."""
        film = sensor.film()
        w, h = (int(x) for x in film.crop_size())
        b = 2 * int(film.rfilter().border_size()) if film.sample_border() else 0  # Mitsuba counts the border too
        return sampler_passes(self.sampler_kind, spp, (w + b) * (h + b), max_samples_per_pass)

    def sensor(self, camera: str):
        """The Mitsuba sensor of ``camera`` ('left'/'right')."""
        return self._sensors[camera]

    def render_pair(self, spp: int, seed: int) -> dict:
        """Both cameras, one launch per pass (the batch sensor; two renders without one):
        ``{"left": (H, W) float32, "right": (H, W) float32}`` radiance, W m^-2 sr^-1.

        A pass keeps pixels x spp < 2^32; more samples are split into passes
        with seeds derived from ``seed``, averaged by their sample counts."""
        if self.batch is None:
            s_l, s_r = (int(x) for x in np.random.SeedSequence([int(seed), 1]).generate_state(2))
            return {"left": self.render("left", spp, s_l), "right": self.render("right", spp, s_r)}
        w = int(self.batch.film().size()[0])
        img = self._render_passes(self.batch, spp, seed)
        return {"left": img[:, : w // 2], "right": img[:, w // 2:]}

    def set_laser_pose(self, to_world_mm: np.ndarray) -> None:
        """Move the projector (Mitsuba ``to_world``, scene units)."""
        if not self.has_laser:
            raise ValueError("the scene has no laser (render.laser is false)")
        self.params[self._laser_key] = self.mi.Transform4f(np.asarray(to_world_mm, float).tolist())
        self.params.update()

    def set_vertices(self, shape_id: str, vertices_mm: np.ndarray) -> None:
        """Move a mesh: new (N, 3) vertex positions (scene units), same N and faces."""
        self.set_meshes({shape_id: vertices_mm})

    def set_meshes(self, vertices_mm: dict) -> None:
        """Move several meshes in one update: ``{shape_id: (N, 3) vertices (scene units)}``."""
        import drjit as dr

        for shape_id, vertices in vertices_mm.items():
            key = f"{shape_id}.vertex_positions"
            v = np.asarray(vertices, np.float32)
            if dr.width(self.params[key]) != v.size:
                raise ValueError(f"{shape_id}: expected {dr.width(self.params[key]) // 3} vertices, got {v.shape}")
            self.params[key] = dr.ravel(self.mi.TensorXf(v))
        self.params.update()

    def render(self, camera: str, spp: int, seed: int, max_samples_per_pass: int = MAX_SAMPLES_PER_PASS) -> np.ndarray:
        """Radiance image (H, W) float32 of ``camera`` ('left'/'right'), W m^-2 sr^-1.

        More than ``max_samples_per_pass`` samples (pixels x spp) are rendered
        in passes (:meth:`passes`, seeds :func:`pass_seed`) averaged by
        their spp: the same estimator as one render at ``spp``. Each pass
        uses the sampler :func:`scenes.samplers.sampler_for` picks for its count."""
        return self._render_passes(self._sensors[camera], spp, seed, max_samples_per_pass)

    def _render_passes(self, sensor, spp: int, seed: int, max_samples_per_pass: int = MAX_SAMPLES_PER_PASS):
        """(H, W) float32 of ``sensor`` at ``spp``, split into passes below ``max_samples_per_pass``."""
        passes = self.passes(sensor, spp, max_samples_per_pass)
        acc = None
        for k, (n, kind) in enumerate(passes):
            a = np.array(self.mi.render(self.scene, sensor=self._sensor_for(sensor, kind), spp=n,
                                        seed=pass_seed(seed, k)), dtype=np.float32)
            a = a[..., 0] if a.ndim == 3 else a
            if len(passes) == 1:
                return a
            acc = a.astype(np.float64) * n if acc is None else acc + a.astype(np.float64) * n
        return (acc / sum(n for n, _ in passes)).astype(np.float32)
