"""Searchable fields: applying a design point to an AgentConfig, the sampling rescale, and batch compatibility."""

from __future__ import annotations

import dataclasses

import pytest

from gcrl_hpo.agents.config import AgentConfig
from gcrl_hpo.agents.hyper import MEMBER_HYPER_FIELDS
from gcrl_hpo.agents.registry import agent_class
from gcrl_hpo.landscape.axes import (
    INT_FIELDS,
    PER_MEMBER_FIELDS,
    SEARCHABLE_FIELDS,
    SHAPE_FIELDS,
    STRUCTURAL_FIELDS,
    apply_point,
    axis_value,
    field_type,
    member_hyper,
    sampling_partners,
    structure_key,
)

BASE = AgentConfig()  # sampling: value 0.2 / 0.5 / 0.3, actor 0 / 1 / 0


def test_the_searchable_fields_and_their_classes():
    assert SEARCHABLE_FIELDS[:2] == ("learning_rate", "awr_temperature") and len(SEARCHABLE_FIELDS) == 19
    assert SEARCHABLE_FIELDS[-2:] == ("high_alpha", "low_alpha")  # HIQL's, appended: the older order is kept
    assert SHAPE_FIELDS == ("actor_width", "value_width", "latent_dim")
    assert set(STRUCTURAL_FIELDS) == {"batch_size", "actor_width", "value_width", "latent_dim"}
    assert set(PER_MEMBER_FIELDS) | set(STRUCTURAL_FIELDS) == set(SEARCHABLE_FIELDS)
    assert set(MEMBER_HYPER_FIELDS) <= set(SEARCHABLE_FIELDS)
    assert [n for n in SEARCHABLE_FIELDS if field_type(n) == "int"] == [
        "batch_size",
        "latent_dim",
        "actor_width",
        "value_width",
    ]
    assert set(INT_FIELDS) == set(STRUCTURAL_FIELDS)
    with pytest.raises(ValueError, match="momentum"):
        field_type("momentum")
    assert sampling_partners("sampling.value_p_randomgoal") == ("sampling.value_p_curgoal", "sampling.value_p_trajgoal")


def test_numeric_fields_are_set():
    values = {
        "learning_rate": 1e-4,
        "awr_temperature": 0.5,
        "batch_size": 256,
        "w_max": 50.0,
        "tau": 0.01,
        "expectile": 0.7,
        "latent_dim": 64,
        "dual_margin": 0.1,
    }
    config = apply_point(BASE, values)
    for name, value in values.items():
        assert getattr(config, name) == value and axis_value(config, name) == value
    assert isinstance(config.batch_size, int) and isinstance(config.latent_dim, int)
    assert config.sampling == BASE.sampling and config.actor_hidden == BASE.actor_hidden
    assert apply_point(BASE, {}) == BASE
    assert apply_point(BASE, {"batch_size": 512.0}).batch_size == 512  # an integral float (JSON) is an int


def test_discount_moves_the_samplers_discount_too():
    config = apply_point(BASE, {"discount": 0.95})
    assert config.discount == 0.95 and config.sampling.discount == 0.95


def test_widths_set_every_hidden_layer_and_keep_the_depth():
    base = BASE.replace(actor_hidden=(64, 64), value_hidden=(32, 32, 32, 32))
    config = apply_point(base, {"actor_width": 16, "value_width": 8})
    assert config.actor_hidden == (16, 16) and config.value_hidden == (8, 8, 8, 8)
    assert axis_value(config, "actor_width") == 16


def test_a_goal_probability_rescales_the_other_two_keeping_their_ratio():
    config = apply_point(BASE, {"sampling.value_p_randomgoal": 0.5})
    s = config.sampling
    assert s.value_p_randomgoal == 0.5
    assert s.value_p_curgoal == pytest.approx(0.2 * 0.5 / 0.7, abs=1e-15)  # 0.142857…
    assert s.value_p_trajgoal == pytest.approx(0.5 * 0.5 / 0.7, abs=1e-15)  # 0.357142…
    assert (s.actor_p_curgoal, s.actor_p_trajgoal, s.actor_p_randomgoal) == (0.0, 1.0, 0.0)  # the other goal kept
    actor = apply_point(BASE, {"sampling.actor_p_curgoal": 0.25}).sampling
    assert (actor.actor_p_curgoal, actor.actor_p_trajgoal, actor.actor_p_randomgoal) == (0.25, 0.75, 0.0)
    both = apply_point(BASE, {"sampling.value_p_curgoal": 0.0, "sampling.actor_p_randomgoal": 1.0}).sampling
    assert (both.value_p_curgoal, both.value_p_trajgoal, both.value_p_randomgoal) == pytest.approx((0.0, 0.625, 0.375))
    assert (both.actor_p_curgoal, both.actor_p_trajgoal, both.actor_p_randomgoal) == (0.0, 0.0, 1.0)


def test_invalid_values_name_the_field():
    cases = [
        ({"expectile": 1.0}, "expectile"),
        ({"batch_size": 256.5}, "batch_size"),
        ({"batch_size": 1}, "batch_size"),
        ({"latent_dim": True}, "latent_dim"),
        ({"actor_width": 0}, "actor_width"),
        ({"tau": float("nan")}, "tau"),
        ({"discount": "0.9"}, "discount"),
        ({"momentum": 0.9}, "momentum"),
        ({"sampling.value_p_curgoal": 1.5}, "sampling.value_p_curgoal"),
        ({"sampling.value_p_curgoal": 0.1, "sampling.value_p_trajgoal": 0.1}, "sampling.value_p_"),
        ({"sampling.actor_p_trajgoal": 0.5}, "sampling.actor_p_trajgoal"),  # partners both 0 in the base
    ]
    for values, name in cases:
        with pytest.raises(ValueError, match=name.replace(".", r"\.")):
            apply_point(BASE, values)
    assert apply_point(BASE, {"sampling.actor_p_trajgoal": 1.0}).sampling == BASE.sampling  # p = 1 needs no ratio


def test_structure_key_tells_which_configurations_share_a_batch():
    key = structure_key(BASE)
    hash(key)
    same = [
        BASE.replace(learning_rate=1e-5, awr_temperature=10.0),
        BASE.replace(expectile=0.7, tau=0.01, w_max=10.0, dual_margin=0.2, discount=0.9),
        apply_point(BASE, {"sampling.value_p_randomgoal": 0.5, "sampling.actor_p_curgoal": 0.5}),
    ]
    for config in same:
        assert structure_key(config) == key, config
    different = [
        BASE.replace(batch_size=256),
        BASE.replace(actor_hidden=(512, 512)),
        apply_point(BASE, {"value_width": 256}),
        BASE.replace(latent_dim=64),
        BASE.replace(layer_norm=False),
        BASE.replace(extractor="ddpgbc"),
        BASE.replace(sampling=dataclasses.replace(BASE.sampling, gc_negative=False)),
        BASE.replace(sampling=dataclasses.replace(BASE.sampling, value_geom_sample=False)),
    ]
    for config in different:
        assert structure_key(config) != key, config
    assert structure_key(agent_class("crl").default_config()) != structure_key(agent_class("gcivl").default_config())


def test_member_hyper_lists_every_member_field_in_the_tuples_order():
    config = apply_point(BASE, {"expectile": 0.7, "sampling.value_p_randomgoal": 0.5})
    hyper = member_hyper(config)
    assert [name for name, _ in hyper] == [n for n in MEMBER_HYPER_FIELDS if n not in ("high_alpha", "low_alpha")]
    values = dict(hyper)
    assert values["expectile"] == 0.7 and values["discount"] == 0.99 and values["tau"] == 0.005
    assert values["sampling.value_p_randomgoal"] == 0.5 and values["sampling.actor_p_trajgoal"] == 1.0
    assert all(isinstance(v, float) for v in values.values())


def test_a_member_carries_hiql_s_level_temperatures_only_where_the_configuration_sets_them():
    base = AgentConfig(expectile=0.8)
    assert "high_alpha" not in dict(member_hyper(base)) and "low_alpha" not in dict(member_hyper(base))
    hyper = dict(member_hyper(apply_point(base, {"high_alpha": 7.0})))
    assert hyper["high_alpha"] == 7.0 and "low_alpha" not in hyper and hyper["expectile"] == 0.8
    assert axis_value(base.replace(awr_temperature=4.0), "low_alpha") == 4.0  # a level left unset takes α
