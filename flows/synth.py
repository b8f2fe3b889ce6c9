"""DVC stages ``synth`` and ``synth_extra``: synthetic scanned houses, one Prefect task per house.

    python -m flows.synth --out data/scenes [--params params.yaml]
    python -m flows.synth --extra --out data/scenes-extra

Reads params.yaml ``synth`` (all keys). Each house is generated into the work cache
(``work/cache/synth/<code hash>/<settings key>/``), keyed by everything that determines it (the
generator's code included), then linked into ``--out``; a rerun reuses every house whose settings
and code did not change.

``--extra`` makes more training houses for the segmenter with the same generator settings: the
``synth_extra`` section gives their number and first seed (after the benchmark's seeds, so no house
of the benchmark's val or test split is repeated), and every one of them is in the ``train`` split,
so none has a held-out style. With them come ``office_floors`` office floors
(``questmaps.synth.office``, from ``office_seed``) so that the segmenter learns corridors and
rows of offices too; the plans of ``office_heldout`` (``ring_office``) are never drawn: they are
the check on office floors the network has not seen.

When params.yaml ``dataset.source`` names a real dataset (matterport3d, structured3d, scannet),
the ``synth`` stage imports it instead (``questmaps.datasets``), one Prefect task per scene, into
the same scene folders: the rest of the DAG runs unchanged on real data.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

from flows.common import (
    WORK_CACHE,
    code_fingerprint,
    configure_environment,
    link_tree,
    run_stage,
    stage_args,
)

configure_environment()

from prefect import flow, task
from prefect.cache_policies import NO_CACHE

from questmaps.config import Config, DatasetConfig, SplitsConfig, SynthConfig, load_config, to_plain
from questmaps.errors import InputError
from questmaps.io.atomic import atomic_path
from questmaps.scaleout import scene_task_runner
from questmaps.synth.generate import dataset_plan, make_scene_folder, write_scenes_table


def extra_config(config: Config) -> SynthConfig:
    """The ``synth`` settings with ``synth_extra``'s ``scenes`` and ``seed``, all in ``train``."""
    base, extra = config.synth, config.synth_extra
    _check_seeds(config, "synth_extra", extra.seed, extra.scenes)
    return replace(base, out=extra.out, scenes=extra.scenes, seed=extra.seed,
                   splits=SplitsConfig(train=1.0, val=0.0, test=0.0))


def extra_office_config(config: Config) -> SynthConfig | None:
    """The ``synth_extra`` office floors (``office_floors`` from ``office_seed``, all in
    ``train``, never a plan of ``office_heldout``), or None when there are none."""
    extra = config.synth_extra
    if extra.office_floors <= 0:
        return None
    _check_seeds(config, "synth_extra office", extra.office_seed, extra.office_floors)
    _check_seeds(config, "synth_extra office", extra.office_seed, extra.office_floors,
                 other=(extra.seed, extra.scenes, "the extra houses'"))
    houses = extra_config(config)
    return replace(houses, scenes=extra.office_floors, seed=extra.office_seed, office_floor_share=1.0,
                   heldout_styles=tuple(houses.heldout_styles) + tuple(extra.office_heldout))


def _check_seeds(config: Config, what: str, seed: int, n: int, *,
                 other: tuple[int, int, str] | None = None) -> None:
    """Refuse seeds ``seed``..``seed + n - 1`` overlapping ``other`` (first seed, count, whose;
    default: the benchmark's)."""
    lo, m, whose = other if other is not None else (config.synth.seed, config.synth.scenes, "the benchmark's")
    if seed < lo + m and seed + n > lo:
        raise InputError(f"{what} seeds {seed}..{seed + n - 1} overlap {whose} {lo}..{lo + m - 1}", config.source)


@task(cache_policy=NO_CACHE, retries=1)
def make_scene(item: dict, cache_dir: str, threads: int) -> dict:
    """Generate one house into ``cache_dir`` (a folder outside the DVC outputs; a house already
    there with the same settings is kept); its table row."""
    return make_scene_folder(item, Path(cache_dir), threads=threads)


@flow(name="synth", validate_parameters=False, task_runner=scene_task_runner(max_workers=2))
def synth_flow(out: Path, cfg: SynthConfig, *more: SynthConfig) -> int:
    """Generate the scenes of ``cfg`` (and of each of ``more``: further sets into the same
    folder and table, e.g. the extra office floors) into ``out``; the number of scenes."""
    plan, settings = [], []
    for c in (cfg, *more):
        splits = {k: v for k, v in asdict(c.splits).items() if v > 0}
        p, run_settings = dataset_plan(
            n_scenes=c.scenes, seed=c.seed, splits=splits,
            heldout_styles=list(c.heldout_styles), heldout_share=c.heldout_share,
            min_rooms=c.min_rooms, max_rooms=c.max_rooms,
            two_storey_share=c.two_storey_share, difficulty=to_plain(c.difficulty),
            office_floor_share=c.office_floor_share,
        )
        plan += p
        settings.append(run_settings | {"config": asdict(c)})
    cache = WORK_CACHE / "synth" / code_fingerprint("flows.synth")  # new generator code: new houses
    futures = [make_scene.submit(item, str(cache / item["key"]), cfg.threads) for item in plan]
    rows = [f.result() for f in futures]
    out.mkdir(parents=True, exist_ok=True)
    for item in plan:
        link_tree(cache / item["key"] / item["scene_id"], out / item["scene_id"])
    write_scenes_table(rows, out)
    import json

    record = settings[0] if not more else {"sets": settings}
    with atomic_path(out / "synth_params.json") as tmp:
        tmp.write_text(json.dumps(record, indent=2, sort_keys=True, default=list))
    return len(rows)


@task(retries=1)
def import_one(cfg: DatasetConfig, scene: str, out: str) -> dict:
    """Import one scene of the configured dataset into ``out`` (resumes an unchanged scene)."""
    from questmaps.datasets.importer import import_scene

    return import_scene(cfg.source, cfg.root, scene, out, density=cfg.density, voxel_m=cfg.voxel_m,
                        frames=cfg.frames, frame_stride=cfg.frame_stride, max_frames=cfg.max_frames or None,
                        annotations=cfg.annotations if cfg.source == "matterport3d" else None,
                        perspective_depth=cfg.perspective_depth)


@flow(name="import", validate_parameters=False, task_runner=scene_task_runner(max_workers=2))
def import_flow(out: Path, cfg: DatasetConfig) -> int:
    from questmaps.datasets.importer import plan_import, write_scenes_table

    if not Path(cfg.root).is_dir():
        raise InputError("dataset.root is not a folder (params.yaml dataset section)", cfg.root or ".")
    wanted = plan_import(cfg.source, cfg.root, scenes=cfg.scenes or None, split=cfg.split or None)
    out.mkdir(parents=True, exist_ok=True)
    rows = [f.result() for f in [import_one.submit(cfg, s, str(out)) for s in wanted]]
    write_scenes_table(rows, out)
    return len(rows)


def main() -> None:
    p = stage_args(__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--extra", action="store_true", help="extra training houses (params.yaml synth_extra)")
    args = p.parse_args()
    config = load_config(args.params)
    if not args.extra and config.dataset.source != "synth":
        n = import_flow(args.out, config.dataset)
        print(f"import {config.dataset.source}: {n} scenes in {args.out}")
        return
    if args.extra:
        office = extra_office_config(config)
        n = synth_flow(args.out, extra_config(config), *([office] if office is not None else []))
    else:
        n = synth_flow(args.out, config.synth)
    print(f"synth: {n} scenes in {args.out}")


if __name__ == "__main__":
    run_stage(main)
