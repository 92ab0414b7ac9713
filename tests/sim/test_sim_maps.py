import re

import numpy as np
import pytest
from extending_examples import run_example

from callwm.errors import UserError
from callwm.sim import maps
from callwm.sim.network import read_network


def test_four_lane_is_a_one_way_four_lane_highway_with_a_middle_section():
    info = maps.resolve("four_lane")
    net = read_network(info.net_path)
    assert list(net.edges) == ["main"] and len(net.edges["main"]) == 4
    lanes = [net.lanes[i] for i in net.edges["main"]]
    assert all(np.isclose(lane.width, 3.5) for lane in lanes)
    length = lanes[0].shape_length
    assert info.section.start > 300 and length - info.section.start - 150 > 300
    ys = [lane.shape[0, 1] for lane in lanes]
    assert np.allclose(np.diff(ys), 3.5)  # lane 0 is the rightmost (southmost, driving east)
    road = net.geometry()
    assert len(road.lane_polygons) == 4 and len(road.markings) == 5
    assert np.isclose(road.bounds[3] - road.bounds[1], 14.0)


def test_a_generator_registered_in_a_script_is_a_map():
    # docs/extending.md's example: a 300 m two-lane road, its task section centred
    last = run_example("A map")
    assert last == "short_two_lane builtin Section(edge='eastbound', start=75.0)"


def test_builtins_are_cached_by_content():
    a = maps.resolve("crossroad").net_path
    stamp = a.stat().st_mtime_ns
    b = maps.resolve("crossroad").net_path
    assert a == b and b.stat().st_mtime_ns == stamp
    net = read_network(a)
    assert any(lane.internal for lane in net.lanes.values())
    assert all(len(net.edges[e]) == 2 for e in net.edges)


@pytest.mark.parametrize("town", maps.CARLA_TOWNS)
def test_carla_towns_resolve_by_name_with_junction_lanes(town):
    assert (town, "carla") in maps.list_maps()
    info = maps.resolve(town)
    assert info.source == "carla" and info.section is None
    assert info.net_path.is_relative_to(maps.cache_root())
    net = read_network(info.net_path)
    internal = [lane for lane in net.lanes.values() if lane.internal]
    assert len(internal) > 20
    # every junction lane links onwards, so routes can cross junctions
    assert all(net.next_lanes(lane.id) for lane in internal)
    stamp = info.net_path.stat().st_mtime_ns
    assert maps.resolve(town).net_path.stat().st_mtime_ns == stamp  # converted once


def test_import_an_xodr_file_and_list_it(carla_maps):
    info = maps.import_xodr(carla_maps / "Town01.xodr", "my_town")
    assert ("my_town", str((carla_maps / "Town01.xodr").resolve())) in maps.list_maps()
    assert maps.resolve("my_town").net_path == info.net_path
    # the same map as the shipped town, converted the same way
    assert (
        read_network(info.net_path).lanes.keys()
        == read_network(maps.resolve("Town01").net_path).lanes.keys()
    )


def test_a_carla_town_name_is_not_taken_by_an_import(carla_maps):
    with pytest.raises(UserError, match="'Town03' is a built-in map name"):
        maps.import_xodr(carla_maps / "Town03.xodr")


def test_town03_elevation_is_dropped_to_planar_shapes():
    info = maps.resolve("Town03")
    assert re.search(r'shape="[-\d.]+,[-\d.]+,[-\d.]+ ', info.net_path.read_text())  # SUMO kept z
    net = read_network(info.net_path)
    assert all(lane.shape.shape[1] == 2 for lane in net.lanes.values())
    road = net.geometry()
    assert road.bounds[2] - road.bounds[0] > 300


def test_bad_maps_are_one_line_user_errors(tmp_path):
    with pytest.raises(UserError, match="unknown map 'nowhere'"):
        maps.resolve("nowhere")
    with pytest.raises(UserError, match="not found"):
        maps.resolve(str(tmp_path / "missing.xodr"))
    bad = tmp_path / "bad.xodr"
    bad.write_text("<OpenDRIVE><road")
    with pytest.raises(UserError, match="not valid XML"):
        maps.import_xodr(bad)
    bad.write_text("<OpenDRIVE><header/></OpenDRIVE>")
    with pytest.raises(UserError, match="not an OpenDRIVE map"):
        maps.import_xodr(bad)
    assert not (maps.cache_root() / "imported" / "bad.net.xml").exists()
