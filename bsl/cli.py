"""``bsl``: the command line. Each command unpacks its arguments and calls one
library function; heavy imports happen inside the command so ``--help`` is
instant. Known errors (:class:`bsl.errors.BslError`) become one line on stderr
and exit code 1.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bsl.errors import BslError

DEFAULT_SCENE = Path(__file__).resolve().parent.parent / "scenes" / "plane_1m.yaml"


def _scene_with_overrides(path, args):
    from scenes.loader import SceneError, load_scene, scene_from_dict

    scene = load_scene(path)
    render = {k: v for k, v in {
        "spp": args.spp, "resolution_scale": args.scale, "threads": args.threads, "variant": args.variant,
        "exr": True if args.exr else None, "noise": False if args.no_noise else None}.items() if v is not None}
    data = scene.model_dump(mode="json")
    data["render"].update(render)
    if args.water is not None:
        data["water"] = None if args.water == "none" else args.water
    if args.seed is not None:
        data["seed"] = args.seed
    return scene_from_dict(data, f"{path} (with command-line overrides)")


def _add_render_flags(p):
    p.add_argument("--spp", type=int, help="samples per pixel (scene: render.spp)")
    p.add_argument("--scale", type=float, help="resolution scale, e.g. 0.5 for 640x512 (scene: render.resolution_scale)")
    p.add_argument("--threads", type=int, help="render threads (0: all CPUs this process may use)")
    p.add_argument("--variant", choices=["auto", "llvm_ad_mono", "cuda_ad_mono", "scalar_rgb"])
    p.add_argument("--water", help="water preset (pure, clear, coastal, turbid, very_turbid) or 'none'")
    p.add_argument("--seed", type=int, help="scene seed")
    p.add_argument("--exr", action="store_true", help="also write float32 radiance EXR files")
    p.add_argument("--no-noise", action="store_true", help="sensor without shot/read noise (mean signal)")


def _render(scene, scene_path, out, progress):
    """``render_dataset``; geometry errors (which know nothing of files) get the scene file's name."""
    from recon.rig import RigGeometryError
    from renderer.groundtruth import HousingError
    from renderer.render_dataset import render_dataset

    try:
        return render_dataset(scene, out, progress=progress)
    except (RigGeometryError, HousingError) as e:
        raise type(e)(f"{scene_path}: {e}") from None


def cmd_render(args) -> int:
    scene = _scene_with_overrides(args.scene, args)
    stats = _render(scene, args.scene, args.out, progress=not args.quiet)
    print(f"{stats.out}: {stats.frames_rendered} frames rendered, {stats.frames_skipped} already done "
          f"({stats.variant}, {stats.t_render:.1f} s rendering, {stats.t_other:.1f} s sensor/ground truth/io)")
    return 0


def cmd_demo(args) -> int:
    scene = _scene_with_overrides(args.scene, args)
    stats = _render(scene, args.scene, args.out, progress=True)
    print(f"demo dataset: {Path(stats.out).resolve()} ({stats.frames_rendered} frames rendered, "
          f"{stats.frames_skipped} already there; {stats.variant})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bsl", description="Underwater binocular structured-light workbench")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("render", help="render a scene's sequence into a dataset folder (resumes)")
    r.add_argument("scene", help="scene YAML file")
    r.add_argument("--out", required=True, help="dataset folder (created; an interrupted run resumes)")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    _add_render_flags(r)
    r.set_defaults(func=cmd_render)
    d = sub.add_parser("demo", help="render the bundled default scene")
    d.add_argument("--scene", default=str(DEFAULT_SCENE))
    d.add_argument("--out", default="out/demo")
    _add_render_flags(d)
    d.set_defaults(func=cmd_demo)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except BslError as e:
        print(f"bsl: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("bsl: interrupted; run the same command again to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
