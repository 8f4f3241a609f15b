"""Validation of the configuration and of grid/config consistency."""

import dataclasses

import pytest

from cfd.config import FlowConfig, KEpsilonConstants
from cfd.grid import Grid
from cfd.solver import FlowModel


def test_defaults_are_launder_spalding():
    c = KEpsilonConstants()
    assert (c.C_mu, c.C1, c.C2, c.C3, c.sigma_k, c.sigma_eps, c.S_c, c.kappa) == \
        (0.09, 1.44, 1.92, 1.0, 1.0, 1.3, 1.0, 0.41)
    cfg = FlowConfig(slope=0.03, depth=0.0385)
    assert cfg.relative_density == pytest.approx(1.6)


@pytest.mark.parametrize("field,value", [("slope", 0.6), ("slope", 0.0), ("depth", -1.0),
                                         ("surface", "free"), ("bed", "sand"), ("roughness", 1.0)])
def test_invalid_values_name_the_field(field, value):
    base = dict(slope=0.03, depth=0.0385)
    base[field] = value
    with pytest.raises(ValueError, match=f"FlowConfig.{field} = "):
        FlowConfig(**base)


def test_replace_validates_again():
    cfg = FlowConfig(slope=0.03, depth=0.0385)
    with pytest.raises(ValueError, match="C2"):
        dataclasses.replace(cfg, constants=KEpsilonConstants(C2=1.0))


def test_model_rejects_inconsistent_grid():
    cfg = FlowConfig(slope=0.03, depth=0.0385)
    with pytest.raises(ValueError, match="depth"):
        FlowModel(Grid(length_x=0.1, nx=1, depth=0.05, ny=16), cfg)
    with pytest.raises(ValueError, match="k_s/30"):
        FlowModel(Grid(length_x=0.1, nx=1, depth=0.0385, ny=200), cfg)
    with pytest.raises(ValueError, match="y_bottom"):
        FlowModel(Grid(length_x=0.1, nx=1, depth=0.0385, ny=16, y_bottom=-0.01), cfg)


def test_stretching_for_first_centre():
    from cfd.grid import stretching_for_first_centre

    r = stretching_for_first_centre(0.0385, 24, 0.0005)
    grid = Grid(length_x=0.1, nx=1, depth=0.0385, ny=24, stretching=r)
    assert grid.y_centres[0] == pytest.approx(0.0005, rel=1e-9)
    with pytest.raises(ValueError, match="first_centre"):
        stretching_for_first_centre(0.0385, 64, 0.0005)  # finer than uniform impossible
