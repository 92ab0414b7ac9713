from callwm.sim.network import read_network

# one edge, SUMO lane 0 a sidewalk, 1 and 2 car lanes, 3 a bus lane, 4 a car lane
NET = """<net>
  <edge id="e" from="a" to="b" priority="1">
    <lane id="e_0" index="0" allow="pedestrian" speed="2" length="100" width="2" shape="0,-3 100,-3"/>
    <lane id="e_1" index="1" speed="30" length="100" width="3.2" shape="0,0 100,0"/>
    <lane id="e_2" index="2" speed="30" length="100" width="3.2" shape="0,3.2 100,3.2"/>
    <lane id="e_3" index="3" allow="bus" speed="30" length="100" width="3.2" shape="0,6.4 100,6.4"/>
    <lane id="e_4" index="4" speed="30" length="100" width="3.2" shape="0,9.6 100,9.6"/>
  </edge>
</net>
"""


def test_neighbours_are_the_adjacent_car_lanes_whatever_lanes_are_left_out(tmp_path):
    path = tmp_path / "side.net.xml"
    path.write_text(NET)
    net = read_network(path)
    assert net.edges["e"] == ["e_1", "e_2", "e_4"]
    assert net.neighbour("e_1", +1) == "e_2" and net.neighbour("e_2", -1) == "e_1"
    assert net.neighbour("e_1", -1) is None  # the sidewalk is no lane to change into
    assert net.neighbour("e_2", +1) is None and net.neighbour("e_4", -1) is None  # a bus lane
    assert net.neighbour("e_4", +1) is None
