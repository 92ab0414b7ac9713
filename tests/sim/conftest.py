import gzip

import pytest

from callwm.sim import maps


@pytest.fixture(scope="session")
def carla_maps(tmp_path_factory):
    """CARLA's towns as plain .xodr files, unpacked from the package into a temporary folder."""
    folder = tmp_path_factory.mktemp("carla-maps")
    for town in maps.CARLA_TOWNS:
        packed = maps.carla_xodr_gz(town)
        (folder / f"{town}.xodr").write_bytes(gzip.decompress(packed))
    return folder
