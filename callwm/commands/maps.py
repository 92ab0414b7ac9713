"""callwm maps"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="maps_command", metavar="ACTION", required=True)
    sub.add_parser("list", help="built-in, CARLA and imported maps, with their source")
    imp = sub.add_parser("import", help="import an OpenDRIVE (.xodr) map")
    imp.add_argument("file", metavar="FILE.xodr")
    imp.add_argument("--name", help="name to store it under (default: the file's stem)")
    show = sub.add_parser("show", help="draw a map to a PNG")
    show.add_argument("name", help="a map name (callwm maps list) or an .xodr file")
    show.add_argument("--out", required=True, help="output PNG")


def run(args: argparse.Namespace) -> int:
    from callwm.sim import maps
    from callwm.sim.network import read_network

    if args.maps_command == "list":
        rows = maps.list_maps()
        width = max(len(n) for n, _ in rows)
        for name, source in rows:
            print(f"{name:<{width}}  {source}")
        return 0
    if args.maps_command == "import":
        info = maps.import_xodr(args.file, args.name)
        net = read_network(info.net_path, info.name)
        internal = sum(lane.internal for lane in net.lanes.values())
        print(
            f"imported '{info.name}': {len(net.edges)} roads, {len(net.lanes)} lanes ({internal} in junctions)"
        )
        return 0
    from callwm.sim.draw import draw_road, save_png

    info = maps.resolve(args.name)
    road = read_network(info.net_path, info.name).geometry()
    out = save_png(draw_road(road), args.out)
    print(f"wrote {out}")
    return 0
