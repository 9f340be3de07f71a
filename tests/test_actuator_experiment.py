"""The plan of the actuator experiment (issue 30): what each variant trains and flies."""
from rampnet.experiments.paper import build_plan, make_config
from rampnet.experiments.sweep import collect_task, train_task


def _tasks(mode="full"):
    """The actuator plan with every variant and both regimes (the --full grid, sized to the
    --full budget, flies two variants in one regime)."""
    from rampnet.experiments.catalog.actuator import VARIANTS

    cfg = make_config(mode, ["actuator"], 1, {"actuator": {
        "variants": list(VARIANTS), "regimes": ["paper", "calibrated"]}})
    plan = build_plan(cfg, 20000)["actuator"]
    return cfg, plan, {t.key: t for t in plan}


def test_every_flight_is_compared_with_the_nominal_of_its_own_knowledge_of_tau():
    cfg, plan, by_key = _tasks()
    c = cfg["actuator"]
    datasets = {t.key: t for t in plan if t.kind == "collect"}
    # one D per (regime, tau), flown on the lagged airframe
    assert len(datasets) == len(c["regimes"]) * len(c["taus"])
    for t in datasets.values():
        assert t.params["config"]["airframe"]["motor_time_constant"] == t.labels["tau"]
    for t in plan:
        if t.kind != "fly":
            continue
        spec, lab = t.params["spec"], t.labels
        assert spec["airframe"]["motor_time_constant"] == lab["tau"]
        mpc_tau = spec["mpc"].get("motor_time_constant", 0.0)
        if lab["role"] == "baseline":
            assert spec["controller"] == "nominal-mpc"
            if lab["variant"] == "airframe":
                assert mpc_tau == lab["tau"] > 0
            elif lab["variant"] == "identified":
                assert datasets[t.params["lag_from"]].labels["tau"] == lab["tau"]
                assert mpc_tau == 0.0  # set when it runs, from its D
            else:
                assert mpc_tau == 0.0 and "lag_from" not in t.params
        elif spec["controller"] != "ideal-mpc":
            model = by_key[t.params["model"]]
            assert model.labels["variant"] == lab["variant"]
            data = datasets[model.deps[0]]
            assert (data.labels["tau"], data.labels["regime"]) == (lab["tau"], lab["regime"])
            want = {"unknown": None, "airframe": "airframe", "identified": "identified"}
            assert model.params.get("motor_time_constant") == want[lab["variant"]]


def test_the_unknown_variant_trains_todays_models():
    """No motor_time_constant in its train tasks' params: the same keys as every other
    experiment's training on the same D."""
    d = collect_task(seed=0, disturbances="calibrated")
    plain = train_task("gp", d, "quick", seed=0)
    assert train_task("gp", d, "quick", seed=0, motor_time_constant=0.0).key == plain.key
    assert train_task("gp", d, "quick", seed=0, motor_time_constant="airframe").key != plain.key


def test_at_tau_zero_the_airframe_variant_is_the_unknown_one():
    _, plan, _ = _tasks()
    assert not any(t.labels.get("tau") == 0.0 and t.labels.get("variant") == "airframe"
                   for t in plan)


def test_an_unknown_variant_is_named_at_planning():
    import pytest

    from rampnet.errors import ConfigError

    cfg = make_config("quick", ["actuator"], 1)
    cfg["actuator"]["variants"] = ["unknown", "oracle-ish"]
    with pytest.raises(ConfigError, match="actuator.variants"):
        build_plan(cfg)
