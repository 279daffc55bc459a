"""The one table of the structs (scdd.generator.schema): the generated structs, defaults, parameter check and
Python views all follow it."""
import math

import numpy as np
import pytest

import scdd
from scdd.generator import schema

ROBOTS = ["five_bar", "triglide", "hexa"]


@pytest.mark.parametrize("name", ROBOTS)
def test_structs_follow_the_schema(name):
    r = scdd.load(name)
    real = r.ffi.sizeof("scdd_real")
    present = [f for f in schema.PARAMS if f.present(r.desc, r.methods)]
    # every parameter is a scdd_real array of the schema's size, and nothing else is in the struct
    total = sum(int(np.prod(f.dims(r._sizes) or [1])) for f in present)
    assert r.ffi.sizeof(f"{name}_params") == total * real
    for f in present:
        v = r.param(f.name) if f.dims(r._sizes) else getattr(r.params, f.name)
        # the defaults written by <robot>_default_params are the description's values
        assert np.allclose(np.asarray(v, dtype=float).ravel(), np.asarray(f.default(r.desc), dtype=float).ravel()), f.name
    for f in schema.DATA:
        assert hasattr(r.data, f.name) == f.present(r.desc, r.methods), f.name


@pytest.mark.parametrize("name", ROBOTS)
def test_parameter_check_covers_every_field(name):
    """<robot>_check_params scans the whole struct: a NaN in any entry of any schema field is found."""
    r = scdd.load(name)
    check = getattr(r.lib, f"{name}_check_params")
    assert check(r.params) == 0
    for f in schema.PARAMS:
        if not f.present(r.desc, r.methods):
            continue
        if f.dims(r._sizes):
            v = r.param(f.name)
            flat = v.reshape(-1)
            old = flat[-1].copy()
            flat[-1] = math.nan
            assert check(r.params) == scdd.runtime.robot.ERR_NONFINITE_INPUT, f.name
            flat[-1] = old
        else:
            old = getattr(r.params, f.name)
            setattr(r.params, f.name, math.nan)
            assert check(r.params) == scdd.runtime.robot.ERR_NONFINITE_INPUT, f.name
            setattr(r.params, f.name, old)
    assert check(r.params) == 0


def test_views_share_memory_with_the_c_struct():
    r = scdd.load("five_bar")
    q, qd = r.assemble([2.1, 0, 0.98, 0])
    base = r.forward(q, qd, [0.2, 0.0])
    r.param("tip_mass")[0] += 0.5   # through the view: the C code sees the heavier tool
    assert r.params.tip_mass[0] == pytest.approx(0.8)
    assert not np.allclose(r.forward(q, qd, [0.2, 0.0]), base)
    assert r.data_view("W").shape == (r.n_v, r.n_ae)
    with pytest.raises(KeyError, match="no field"):
        scdd.load("five_bar", methods=["scdd"]).data_view("kkt")
