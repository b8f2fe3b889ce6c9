"""How much of each generated house's furniture a person can walk up to.

For every room of houses built from a range of seeds, the floor a person can stand on is the room
shrunk by half a shoulder width (0.25 m), minus the footprint of every object reaching down to
the floor (rugs and objects standing on others excepted) grown by the same; its largest piece is
the room's walkway (``questmaps.synth.furnish.out_of_reach``, the furnisher's own rule). A floor object is cut off where its footprint lies farther than arm's reach
(0.6 m) from that walkway: walled off behind a shower across a narrow bathroom, a chair boxed in
between its table and the wall. Such an object cannot be filmed from close by or walked to, by
the generator's own walk or by a person scanning the house.

Prints one JSON line: houses, objects, floor objects, those cut off, the houses with at least one,
and the categories cut off most::

    .venv/bin/python benchmarks/furniture_access.py --seeds 2000 2060                 # as the generator furnishes
    .venv/bin/python benchmarks/furniture_access.py --seeds 2000 2060 --walkways off  # as it did before
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import numpy as np

from questmaps.synth.build import build_house
from questmaps.synth.furnish import out_of_reach, walked_round


def cut_off(house) -> list[str]:
    """The categories of ``house``'s floor objects out of reach of their room's walkway
    (``questmaps.synth.furnish.out_of_reach``)."""
    floor_z = {lv.index: lv.floor_z for lv in house.levels}
    out = []
    for room in house.rooms:
        mine = [o for o in house.objects if o.room_id == room.room_id]
        lost, _ = out_of_reach(room.polygon, mine, floor_z=floor_z.get(room.level, 0.0))
        out += [mine[i].category for i in lost]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs=2, default=[2000, 2060], metavar=("FIRST", "END"))
    ap.add_argument("--max-rooms", type=int, default=8)
    ap.add_argument("--walkways", choices=["on", "off"], default="on",
                    help="off: the furnisher takes each object's first valid pose, as it did before "
                         "it kept walkways (the same houses as that code)")
    args = ap.parse_args()
    if args.walkways == "off":
        from questmaps.synth import furnish

        furnish._Access.first_clear = lambda self, placed, boxes: 0
    t0 = time.perf_counter()
    houses = objects = floor_objects = houses_cut = 0
    cats: Counter = Counter()
    for seed in range(*args.seeds):
        house = build_house(seed=seed, min_rooms=3, max_rooms=args.max_rooms)
        floor_z = {lv.index: lv.floor_z for lv in house.levels}
        rooms = {r.room_id: r for r in house.rooms}
        houses += 1
        objects += len(house.objects)
        floor_objects += sum(walked_round(o, floor_z.get(rooms[o.room_id].level, 0.0))
                             for o in house.objects if o.room_id in rooms)
        lost = cut_off(house)
        cats.update(lost)
        houses_cut += bool(lost)
    print(json.dumps({"seeds": args.seeds, "houses": houses, "objects": objects, "floor_objects": floor_objects,
                      "cut_off": sum(cats.values()), "houses_with_one": houses_cut,
                      "categories": dict(cats.most_common(10)),
                      "walkways": args.walkways, "seconds": round(time.perf_counter() - t0, 1)}))


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
