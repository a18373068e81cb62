"""``generate_dataset``: render a synthetic BOP dataset on the CPU.

Every image shows each target object once (obj ids 1..N in the order given), at a random pose over the
view sphere, in front of a random background, partly occluded by random distractors, under random light,
with sensor noise and blur. Image ``im_id`` of scene ``scene_id`` of a split is drawn from its own seed
``(seed, split, scene_id, im_id)``, so the files do not depend on the number of workers.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import queue
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy.special import ndtri

from cov2pose._files import OutputDirCheck, check_output_dir, holds_output, marker_command, writing_into
from cov2pose.data.synthetic.layout import place_occluders, place_targets
from cov2pose.data.synthetic.objects import (
    DEFAULT_OBJECTS,
    ObjectModel,
    load_distractor_mesh,
    load_mesh_file,
    load_object_mesh,
    primitive_meshes,
)
from cov2pose.data.synthetic.spec import SynthSpec, check_count
from cov2pose.data.synthetic.symmetry import model_symmetries
from cov2pose.errors import UserError
from cov2pose.render import Instance, Light, project_points

if TYPE_CHECKING:
    from multiprocessing.queues import Queue

SPLITS = (("train_pbr", 0), ("test", 1))
FIXED_BACKGROUND_SEED = 1  # scene.background="fixed": the one background every image shows
# What generate_dataset writes at the top of its output folder (and removes with overwrite=True).
OWNED_ENTRIES = (
    "models",
    "train_pbr",
    "test",
    "camera.json",
    "test_targets_bop19.json",
    "dataset_info.json",
    "preview.png",
)
NEAR_MM, FAR_MM = 10.0, 20000.0
# Standard normal quantiles at the centres of 256 equal-probability bins.
_NORMAL_QUANTILES = ndtri((np.arange(256) + 0.5) / 256)


@dataclass(frozen=True)
class SceneJob:
    split: str
    split_code: int
    scene_id: int
    im_ids: tuple[int, ...]


def resolve_objects(
    objects, meshes: Sequence = (), mesh_units: str = "auto", symmetries: Mapping[str, str] | None = None
) -> list[ObjectModel]:
    """Target models in obj-id order: the named default objects, then the mesh files.

    objects=None means DEFAULT_OBJECTS when no meshes are given and none otherwise. ``symmetries`` maps an
    object's name (a catalogue name, or a mesh file's stem) to a statement (see
    :func:`~cov2pose.data.synthetic.symmetry.stated_symmetries`); every other object's symmetries are the
    catalogue's declared ones or, for a user's mesh, detected from its shape and colours.
    """
    if isinstance(objects, str):
        objects = [objects]
    if isinstance(meshes, (str, os.PathLike)):
        meshes = [meshes]
    names = list(DEFAULT_OBJECTS if objects is None and not meshes else objects or [])
    models = [load_object_mesh(name) for name in names]
    models += [load_mesh_file(path, units=mesh_units) for path in meshes]
    if not models:
        raise ValueError("no objects: give object names and/or mesh files")
    seen: dict[str, int] = {}
    for model in models:  # mesh stems may clash with each other or with default names
        count = seen.get(model.name, 0)
        seen[model.name] = count + 1
        if count:
            model.name = f"{model.name}_{count + 1}"
    statements = dict(symmetries or {})
    unknown = sorted(set(statements) - {m.name for m in models})
    if unknown:
        raise ValueError(
            f"symmetry given for {unknown}, which are not among the objects {[m.name for m in models]}"
        )
    for model in models:
        model.symmetries = model_symmetries(
            model.mesh, statements.get(model.name, "detect"), model.symmetries
        )
    return models


class SceneRenderer:
    """Per-process state: one OpenGL renderer with the targets and distractors uploaded."""

    def __init__(self, objects: list[ObjectModel], spec: SynthSpec):
        from cov2pose.data.synthetic.backgrounds import load_background_textures
        from cov2pose.render import Renderer

        self.objects, self.width, self.height = objects, spec.width, spec.height
        self.K, self.config, self.seed = spec.intrinsics(), spec.scene, spec.seed
        self.rgb_format, self.write_depth = spec.rgb_format, spec.write_depth
        self.renderer = Renderer(spec.width, spec.height, near=NEAR_MM, far=FAR_MM)
        for i, model in enumerate(objects):
            self.renderer.add_mesh(f"target{i}", model.mesh)
        self.distractors = primitive_meshes() + [load_distractor_mesh("lego")]
        for i, model in enumerate(self.distractors):
            self.renderer.add_mesh(f"distractor{i}", model.mesh)
        self._vertices = {
            f"target{i}": np.asarray(m.mesh.vertices, np.float64) for i, m in enumerate(objects)
        }
        self._vertices.update(
            {
                f"distractor{i}": np.asarray(m.mesh.vertices, np.float64)
                for i, m in enumerate(self.distractors)
            }
        )
        self.textures = load_background_textures()
        self.centers = [m.center for m in objects]
        self.radii = [m.radius for m in objects]

    def close(self) -> None:
        self.renderer.release()

    def _light(self, rng: np.random.Generator) -> Light:
        cfg = self.config
        elevation = np.radians(rng.uniform(*cfg.light_elevation))
        azimuth = rng.uniform(0, 2 * np.pi)
        direction = (
            np.sin(elevation) * np.cos(azimuth),
            np.sin(elevation) * np.sin(azimuth),
            -np.cos(elevation),
        )
        return Light(
            direction, rng.uniform(*cfg.ambient), rng.uniform(*cfg.diffuse), rng.uniform(0.85, 1.0, 3)
        )

    def render_image(self, rng: np.random.Generator) -> dict:
        """One image: rgb (H, W, 3) uint8, depth (H, W) mm, gts [(obj_id, R, t)], full and visible masks."""
        import cv2

        from cov2pose.data.synthetic.backgrounds import random_background

        cfg, K, n = self.config, self.K, len(self.objects)
        targets = place_targets(rng, self.centers, self.radii, K, self.width, self.height, cfg)
        target_instances = [Instance(f"target{p.index}", p.R, p.t) for p in targets]
        light = self._light(rng)
        silhouettes: dict[int, np.ndarray] = {}  # full masks drawn alone; they depend on the targets only
        pool_centers = [d.center for d in self.distractors]
        pool_radii = [d.radius for d in self.distractors]
        for attempt in range(4):
            count = cfg.occluders if attempt < 3 else 0  # last resort: no distractors at all
            occluders = place_occluders(rng, targets, self.radii, pool_centers, pool_radii, K, count, cfg)
            instances = target_instances + [
                Instance(f"distractor{p.index}", p.R, p.t, tint=rng.uniform(0.15, 1.0, 3)) for p in occluders
            ]
            result = self.renderer.render(instances, K, light)
            visible = [result.instance == i + 1 for i in range(n)]
            full = self._full_masks(instances, n, visible, silhouettes)
            px_all = np.array([np.count_nonzero(m) for m in full])
            px_visib = np.array([np.count_nonzero(v) for v in visible])
            if not occluders or np.all(px_visib >= cfg.min_visib_fract * px_all):
                break
        if cfg.background == "fixed":  # the same background (drawn from a fixed seed) behind every image
            rgb = random_background(
                np.random.default_rng(FIXED_BACKGROUND_SEED), self.width, self.height, self.textures
            )
        else:
            rgb = random_background(rng, self.width, self.height, self.textures)
        cv2.copyTo(result.rgb, (result.instance > 0).view(np.uint8), rgb)
        rgb = self._sensor(rng, rgb)
        depth = result.depth
        depth_scale = 0.1 if float(depth.max()) < 6500.0 else 1.0
        gts = [(p.index + 1, p.R, p.t) for p in targets]
        return {
            "rgb": rgb,
            "depth": depth,
            "depth_scale": depth_scale,
            "gts": gts,
            "full": full,
            "visib": visible,
        }

    def _box(self, instance: Instance) -> tuple[float, float, float, float]:
        """(u_min, v_min, u_max, v_max) of an instance's projected vertices; all if behind the camera."""
        uv = project_points(self._vertices[instance.key], self.K, instance.R, instance.t)
        if np.isnan(uv).any():
            return (-np.inf, -np.inf, np.inf, np.inf)
        (u0, v0), (u1, v1) = uv.min(axis=0), uv.max(axis=0)
        return float(u0), float(v0), float(u1), float(v1)

    def _full_masks(self, instances, n, visible, cache) -> list[np.ndarray]:
        """Full silhouettes of the n targets (the first n instances).

        Pixels of an instance lie inside the box of its projected vertices, so a target whose box meets
        no other instance's box cannot be occluded: its full mask is its visible mask. Only the others
        are drawn alone (and cached in ``cache`` across occluder re-draws).
        """
        boxes = [self._box(inst) for inst in instances]

        def meet(a, b, margin=1.0):
            return (
                a[0] - margin <= b[2]
                and b[0] - margin <= a[2]
                and a[1] - margin <= b[3]
                and b[1] - margin <= a[3]
            )

        need = [
            k
            for k in range(n)
            if k not in cache and any(meet(boxes[k], boxes[j]) for j in range(len(instances)) if j != k)
        ]
        if need:
            masks = self.renderer.render_silhouettes([instances[k] for k in need], self.K)
            cache.update(zip(need, masks, strict=True))
        return [cache[k] if k in cache else visible[k] for k in range(n)]

    def _sensor(self, rng: np.random.Generator, rgb: np.ndarray) -> np.ndarray:
        """Gaussian blur (sometimes) and Gaussian noise, quantised to integers, with saturation."""
        import cv2

        cfg = self.config
        if rng.random() < cfg.blur_prob:
            rgb = cv2.GaussianBlur(rgb, (0, 0), rng.uniform(*cfg.blur_sigma))
        sigma = rng.uniform(*cfg.noise_std)
        if sigma > 0:
            # Random bytes through the normal quantile table: Gaussian noise at a third of the cost of
            # standard_normal on 640x480x3.
            codes = np.frombuffer(rng.bytes(rgb.size), np.uint8).reshape(rgb.shape)
            noise = np.round(_NORMAL_QUANTILES * sigma).astype(np.int16)[codes]
            rgb = cv2.add(rgb, noise, dtype=cv2.CV_8U)
        return rgb

    def run_job(
        self, job: SceneJob, out_dir: Path, on_image: Callable[[], object] | None = None
    ) -> list[dict]:
        """Render and write one scene; return its test targets (BOP'19: instances visible >= 10%)."""
        from cov2pose.data.synthetic.bop_writer import SceneWriter

        writer = SceneWriter(Path(out_dir) / job.split, job.scene_id, self.rgb_format, self.write_depth)
        targets = []
        for im_id in job.im_ids:
            rng = np.random.default_rng([self.seed, job.split_code, job.scene_id, im_id])
            image = self.render_image(rng)
            infos = writer.add_image(
                im_id,
                image["rgb"],
                image["depth"],
                self.K,
                image["depth_scale"],
                image["gts"],
                image["full"],
                image["visib"],
            )
            counts: dict[int, int] = {}
            for (obj_id, _, _), info in zip(image["gts"], infos, strict=True):
                if info["visib_fract"] >= 0.1:
                    counts[obj_id] = counts.get(obj_id, 0) + 1
            targets += [
                {"im_id": im_id, "inst_count": c, "obj_id": o, "scene_id": job.scene_id}
                for o, c in sorted(counts.items())
            ]
            if on_image is not None:
                on_image()
        writer.finish()
        return targets if job.split == "test" else []


# ---------------------------------------------------------------- worker processes (spawn)
_STATE: SceneRenderer | None = None
_INIT_ERROR: BaseException | None = None
_PROGRESS: Queue | None = None


def _worker_init(state_args: tuple, progress_queue: Queue, rasteriser_threads: int) -> None:
    global _STATE, _PROGRESS, _INIT_ERROR
    _PROGRESS = progress_queue
    # llvmpipe starts one rasteriser thread per core in every process: share the cores among workers
    # (read when the context is created; a value the user set wins). Images do not depend on it.
    os.environ.setdefault("LP_NUM_THREADS", str(rasteriser_threads))
    try:
        _STATE = SceneRenderer(*state_args)
    except Exception as exc:  # a failing initializer would make the pool respawn workers forever
        _INIT_ERROR = exc


def _worker_run(job: SceneJob, out_dir: str) -> list[dict]:
    if _STATE is None or _PROGRESS is None:
        raise RuntimeError(f"a synth worker could not start its renderer: {_INIT_ERROR}") from _INIT_ERROR
    progress = _PROGRESS
    return _STATE.run_job(job, Path(out_dir), on_image=lambda: progress.put(1))


GENERATOR = "cov2pose.data.synthetic"  # dataset_info.json's "generator"


def _written_by_generator(folder: Path) -> bool:
    """A dataset written before the output marker existed: its dataset_info.json names this generator."""
    try:
        info = json.loads((folder / "dataset_info.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(info, dict) and info.get("generator") == GENERATOR


def writing_dataset(out_dir: Path, overwrite: bool):
    """:func:`~cov2pose._files.writing_into` ``out_dir`` for synth: refuse a non-empty folder unless it holds
    a dataset this generator wrote and ``overwrite`` is set. The new dataset is written into a staging
    folder and replaces only the files synth wrote last time; any other folder (a real BOP dataset) and
    any other file is never touched."""
    options = _check_dataset_dir(out_dir, overwrite)
    return writing_into(out_dir, "synth", (*OWNED_ENTRIES, ".*.partial"), **options)


def _check_dataset_dir(out_dir: Path, overwrite: bool) -> OutputDirCheck:
    """Raise unless synth may write into ``out_dir`` (nothing is written); the options of that check."""
    option = None if overwrite else "--overwrite (overwrite=True)"
    complete = (out_dir / "dataset_info.json").is_file()
    if option and marker_command(out_dir) == "synth" and holds_output(out_dir) and not complete:
        raise FileExistsError(
            f"output folder {out_dir}: holds an incomplete dataset (no dataset_info.json: an interrupted "
            f"`cov2pose synth`); pass {option} to replace it (nothing was changed)"
        )
    options: OutputDirCheck = {
        "legacy": _written_by_generator,
        "what": "output folder",
        "overwrite_option": option,
    }
    check_output_dir(out_dir, "synth", **options)
    return options


def generate_dataset(
    out_dir,
    spec: SynthSpec | None = None,
    *,
    workers: int = 1,
    overwrite: bool = False,
    progress: bool = True,
    **spec_fields,
) -> Path:
    """Write a synthetic BOP dataset described by ``spec`` (or by :class:`SynthSpec` fields given as keywords,
    ``generate_dataset(out, objects=["duck"], n_train=100)``) to ``out_dir``; returns its path.

    workers: processes (spawned, one renderer each); the files are byte-identical for any number of workers.
    Raises FileExistsError for a non-empty out_dir that holds no dataset of this generator, or holds one and
    ``overwrite`` is False, ValueError for bad settings, FileNotFoundError / ValueError for unusable meshes;
    all of them before anything is written.
    """
    if spec is None:
        spec = SynthSpec(**spec_fields)
    elif spec_fields:
        raise TypeError(f"generate_dataset: give a SynthSpec or its fields, not both ({sorted(spec_fields)})")
    workers = check_count("workers", workers, 1)
    out_dir = Path(out_dir)
    _check_dataset_dir(out_dir, overwrite)  # before the meshes are read: a refusal comes at once
    models = resolve_objects(spec.objects, spec.meshes, spec.mesh_units, spec.symmetries)
    check_in_view(models, spec)
    with writing_dataset(out_dir, overwrite) as staging:
        _write_models_and_camera(staging, models, spec)
        targets = _render_scenes(staging, models, spec, workers, progress)
        _write_summary(staging, models, spec, targets)
    return out_dir


def check_in_view(models: list[ObjectModel], spec: SynthSpec) -> None:
    """Refuse an object the camera cannot show: at the distance that gives it the scene's apparent size it
    would lie beyond the far plane (a mesh in mm read as m: a building) or before the near plane."""
    from cov2pose.data.synthetic.layout import _depth_for_radius

    K = spec.intrinsics()  # spec.K is null for the default camera
    f = float(min(K[0, 0], K[1, 1]))
    smallest, largest = (a * min(spec.width, spec.height) / 2.0 for a in spec.scene.apparent_size)
    for model in models:
        far = _depth_for_radius(f, model.radius, smallest) + model.radius
        near = _depth_for_radius(f, model.radius, largest) - model.radius
        if far > FAR_MM or near < NEAR_MM:
            plane = f"far plane ({FAR_MM:g} mm)" if far > FAR_MM else f"near plane ({NEAR_MM:g} mm)"
            raise ValueError(
                f"object {model.name!r} ({model.source}): bounding radius {model.radius:.4g} mm puts it "
                f"{far if far > FAR_MM else near:.4g} mm from the camera, beyond the renderer's {plane}; "
                "every image would miss it. Check the units and scale of the mesh"
            )


def _write_models_and_camera(out_dir: Path, models: list[ObjectModel], spec: SynthSpec) -> None:
    from cov2pose.data.synthetic.bop_writer import dump_json, write_models

    write_models(out_dir, models)
    K = spec.intrinsics()
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    camera = {
        "cx": cx,
        "cy": cy,
        "depth_scale": 0.1,
        "fx": fx,
        "fy": fy,
        "height": spec.height,
        "width": spec.width,
    }
    dump_json(out_dir / "camera.json", camera, one_line_entries=False)


def _scene_jobs(spec: SynthSpec) -> list[SceneJob]:
    """Both splits cut into scenes of ``spec.images_per_scene`` images."""
    jobs = []
    for split, code in SPLITS:
        count = spec.n_train if code == 0 else spec.n_test
        size = spec.images_per_scene
        for scene_id in range(math.ceil(count / size)):
            jobs.append(
                SceneJob(
                    split, code, scene_id, tuple(range(scene_id * size, min(count, (scene_id + 1) * size)))
                )
            )
    return jobs


def _render_scenes(out_dir: Path, models, spec: SynthSpec, workers: int, progress: bool) -> list[dict]:
    """Render every scene (in this process, or in ``workers`` spawned ones); returns the test targets."""
    from tqdm.auto import tqdm

    jobs = _scene_jobs(spec)
    for split, _ in SPLITS:
        (out_dir / split).mkdir(exist_ok=True)
    bar = tqdm(total=spec.n_train + spec.n_test, unit="img", desc="cov2pose synth", disable=not progress)
    try:
        if workers > 1:
            return _run_pool(jobs, out_dir, (models, spec), min(workers, len(jobs)), bar)
        renderer = SceneRenderer(models, spec)
        try:
            return [t for job in jobs for t in renderer.run_job(job, out_dir, on_image=lambda: bar.update(1))]
        finally:
            renderer.close()
    finally:
        bar.close()


def _write_summary(out_dir: Path, models: list[ObjectModel], spec: SynthSpec, targets: list[dict]) -> None:
    """test_targets_bop19.json, preview.png and, last (it marks a complete dataset), dataset_info.json."""
    from cov2pose.data.synthetic.bop_writer import dump_json
    from cov2pose.data.synthetic.digest import dataset_digest

    targets = sorted(targets, key=lambda d: (d["scene_id"], d["im_id"], d["obj_id"]))
    dump_json(out_dir / "test_targets_bop19.json", targets)
    if spec.preview:
        from cov2pose.data.synthetic.preview import write_preview

        write_preview(out_dir, split="train_pbr" if spec.n_train else "test")
    info = {
        "generator": GENERATOR,
        "seed": spec.seed,
        "width": spec.width,
        "height": spec.height,
        "cam_K": [float(x) for x in spec.intrinsics().reshape(9)],
        "n_train": spec.n_train,
        "n_test": spec.n_test,
        "images_per_scene": spec.images_per_scene,
        "objects": [{"obj_id": i, "name": m.name, "source": m.source} for i, m in enumerate(models, start=1)],
        "scene": spec.scene.to_dict(),
        "digest": dataset_digest(out_dir, OWNED_ENTRIES),  # of every file written above
    }
    dump_json(out_dir / "dataset_info.json", info, one_line_entries=False)


def _run_pool(jobs, out_dir, state_args, workers, bar) -> list[dict]:
    """Render ``jobs`` in ``workers`` spawned processes; a worker that dies (killed, out of memory) stops the
    run with a UserError: a multiprocessing.Pool would replace it and wait forever for its job."""
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    ctx = mp.get_context("spawn")  # a fork after an EGL context exists hangs
    progress_queue = ctx.Queue()
    targets: list[dict] = []
    threads = max(1, (os.cpu_count() or 1) // workers)
    initargs = (state_args, progress_queue, threads)
    pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init, initargs=initargs)
    try:
        pending = {pool.submit(_worker_run, job, str(out_dir)) for job in jobs}
        while pending:
            done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            _drain(progress_queue, bar)
            for future in done:
                targets += future.result()  # re-raises a worker's exception here
    except BrokenProcessPool as exc:
        raise UserError(
            f"a synth worker process died before its scene was written (killed, or out of memory?); "
            f"{out_dir} holds no complete dataset: run again, with fewer --workers if memory is short"
        ) from exc
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    _drain(progress_queue, bar)  # the last progress ticks
    return targets


def _drain(progress_queue, bar) -> None:
    try:
        while True:
            bar.update(progress_queue.get(timeout=0.05))
    except queue.Empty:
        pass
