"""Whatever a diagram file holds, loading it either builds a diagram or raises one located UserError."""

import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

from sim.errors import UserError
from sim.loader import loads

scalars = st.one_of(st.none(), st.booleans(), st.integers(-3, 3), st.floats(allow_nan=True, allow_infinity=True),
                    st.sampled_from(["", "$kp", "${1/0}", "a.y -> b.u", "g.y -> s.u1", "src.y", "Gain", "PID",
                                     "LTI", "Constant", "-", "->", "$", "${", "x.y.z"]))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                       st.dictionaries(st.sampled_from(
                                                           ["type", "k", "value", "period", "offset", "sys",
                                                            "tf", "blocks", "wires", "u", "y", "signs"]),
                                                           inner, max_size=3)), max_leaves=8)
block = st.fixed_dictionaries({"type": st.sampled_from(["Gain", "Constant", "Sum", "LTI", "PID", "Nope", "sub"])},
                              optional={"k": values, "value": values, "signs": values, "sys": values,
                                        "period": values, "kp": values})
files = st.fixed_dictionaries(
    {"duration": st.one_of(st.just(0.01), scalars)},
    optional={"dt": st.one_of(st.just(0.001), scalars), "params": st.dictionaries(st.sampled_from(["kp", "x"]),
                                                                               values, max_size=2),
              "blocks": st.dictionaries(st.sampled_from(["g", "s", "src", "1", "a b"]), st.one_of(block, values),
                                        max_size=3),
              "wires": st.one_of(st.lists(st.sampled_from(["src.y -> g.u", "g.y -> s.u1", "s.y -> g.u", "x -> y",
                                                           "src.y -> src.y"]), max_size=3), values),
              "log": values, "subsystems": st.one_of(values, st.just({"sub": {"blocks": {"g": {"type": "Gain"}},
                                                                                "inputs": {"u": "g.u"},
                                                                                "outputs": {"y": "g.y"}}})),
              "seed": scalars, "ensemble": scalars})


@settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(files)
def test_loading_never_raises_anything_but_a_user_error(data):
    text = yaml.safe_dump(data)
    try:
        loads(text, name="f.yaml")
    except UserError as e:
        assert "\n" not in str(e) and str(e)


valid_header = st.fixed_dictionaries(
    {"duration": st.just(0.01), "blocks": st.dictionaries(st.sampled_from(["g", "s", "src"]), block, min_size=1,
                                                         max_size=3)},
    optional={"params": st.dictionaries(st.sampled_from(["kp", "x"]), values, max_size=2),
              "wires": st.lists(st.sampled_from(["src.y -> g.u", "g.y -> s.u1", "s.y -> g.u", "x -> y",
                                                 "src.y -> src.y", "g.y -> s.u2", "src.y -> s.u1"]), max_size=4),
              "subsystems": st.just({"sub": {"blocks": {"g": {"type": "Gain"}}, "inputs": {"u": "g.u"},
                                             "outputs": {"y": "g.y"}}}),
              "log": st.lists(st.sampled_from(["*", "g.*", "nope", "s.y"]), max_size=2)})


@settings(max_examples=400, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(valid_header)
def test_blocks_and_wires_never_raise_anything_but_a_user_error(data):
    import sim
    try:
        d = loads(yaml.safe_dump(data), name="f.yaml")
    except UserError as e:
        assert "\n" not in str(e) and str(e)
        return
    try:
        sim.run(d)
    except UserError as e:      # e.g. a NaN parameter reaching a signal
        assert "\n" not in str(e)
