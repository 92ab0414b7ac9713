import pytest

from callwm.comm.error import C_SWEEP
from callwm.errors import UserError
from callwm.experiments.sweep import sweep


def test_c_sweep_values_span_always_to_never_widen():
    for measure, values in C_SWEEP.items():
        assert values[0] == 0.0, measure  # every window mean exceeds 0: always widen
        assert list(values) == sorted(set(values)), measure
    assert C_SWEEP["latent"][-1] > 8.0  # above the largest possible latent error
    assert C_SWEEP["bev"][-1] > 255.0


def test_a_sweep_of_another_key_needs_values(smoke_cfg, tmp_path):
    with pytest.raises(UserError, match="--values"):
        sweep(smoke_cfg, "sim.vehicles", None, tmp_path / "sw")
    assert not (tmp_path / "sw").exists()
