import pytest


@pytest.fixture(scope="session")
def carla_maps():
    """CARLA's Town01/Town03 .xodr, in the shared folder beside the repository."""
    from pathlib import Path

    folder = Path(__file__).resolve().parents[2].parent / "shared" / "maps"
    assert (folder / "Town01.xodr").is_file(), f"CARLA maps not found in {folder}"
    return folder
