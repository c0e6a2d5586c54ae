"""The command line is generated from the config dataclasses: every field of every algorithm's
config (and of the pipeline's) is a flag that reaches its config, ``--help`` shows each field's
docstring and default, ``--config FILE`` sets fields, and nothing is accepted and then ignored."""
from __future__ import annotations

import dataclasses
import json
import typing

import pytest

from navsuite.cli import build_parser, train_config
from navsuite.flags import _unwrap_optional, config_values, field_docs
from navsuite.learn.algorithms import ALGORITHMS, algorithm
from navsuite.learn.configs import NETS, QUERIES, A3CConfig, DQNConfig, PipelineConfig
from navsuite.learn.nets import PolicyNet
from navsuite.learn.runs import PolicyCard, save_checkpoint

NOT_FLAGS = {"algo", "env_kwargs", "action_names"}
"""What the command sets itself for imitation (``--algo``, and the dataset's options); RL
algorithms expose ``env_kwargs`` too."""


def _value_for(name: str, kind: typing.Any, default: typing.Any) -> tuple[str, typing.Any]:
    """A valid non-default command-line value for a field, and the value the config should hold."""
    kind, _ = _unwrap_optional(kind)
    special = {"task": ("grid15", "grid15"), "net": ("paper" if default != "paper" else "fast",) * 2,
               "query": ("dagger", "dagger"), "remote": ("127.0.0.1:9", "127.0.0.1:9"),
               "processes": ("2", 2), "workers": ("3", 3), "budget": ("0.25", 0.25), "gamma": ("0.9", 0.9),
               "epsilon_start": ("0.9", 0.9), "epsilon_end": ("0.1", 0.1), "alpha_start": ("0.4", 0.4),
               "alpha_end": ("0.1", 0.1), "demo_fraction": ("0.5", 0.5), "auxiliary_targets": ("2", (2,))}
    if name in special:
        return special[name]
    if kind is bool:
        return ("--no-" if default else "--") + name.replace("_", "-"), not default
    if kind is int:
        return str((default or 1) + 1), (default or 1) + 1
    if kind is float:
        return str((default or 0.5) * 1.5), (default or 0.5) * 1.5
    if typing.get_origin(kind) is dict:
        return json.dumps({"privileged": False}), {"privileged": False}
    return "some_value", "some_value"


@pytest.fixture(scope="module")
def init_checkpoint(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("init") / "bc.pt"
    card = PolicyCard("grid15", "bc", "fast", (84, 84, 1), 4)
    save_checkpoint(path, card, model=PolicyNet("fast", (84, 84, 1), 4).state_dict())
    return str(path)


KEPT_AT_DEFAULT = {"a3c": {"demo_dir", "init_checkpoint", "anchor_coef"}, "a3c_demos": {"init_checkpoint", "anchor_coef"},
                   "a3c_init": {"demo_dir"},
                   "dqn": {"init_checkpoint"}, "dqn_demos": {"init_checkpoint"}, "dqfd": {"init_checkpoint"},
                   "dqn_init": {"frame_stack"}}
"""Fields a valid config of that algorithm must leave alone (A3C from scratch refuses
demonstrations, and without a start it has no policy to anchor to; an imitation checkpoint sees
single frames); the other algorithms set them."""


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_every_flag_of_every_algorithm_reaches_its_config(algo, init_checkpoint):
    chosen = algorithm(algo)
    cls = chosen.config_class()
    hints = typing.get_type_hints(cls)
    argv, expected = ["train", "--algo", algo], {}
    for item in dataclasses.fields(cls):
        imitation_only = item.name in NOT_FLAGS and not (item.name == "env_kwargs" and chosen.family != "imitation")
        if imitation_only or item.name in KEPT_AT_DEFAULT.get(algo, ()):
            continue
        default = item.default if item.default is not dataclasses.MISSING else None
        if item.name == "init_checkpoint":
            text, value = init_checkpoint, init_checkpoint
        elif item.name == "net" and chosen.starts_from_policy:
            text, value = "fast", "fast"  # the checkpoint's
        else:
            text, value = _value_for(item.name, hints[item.name], default)
        is_switch = _unwrap_optional(hints[item.name])[0] is bool
        argv += [text] if is_switch else [f"--{item.name.replace('_', '-')}", text]
        expected[item.name] = value
    config = train_config(build_parser(algo).parse_args(argv))
    assert len(expected) >= 8
    for name, value in expected.items():
        assert getattr(config, name) == value, f"--{name} of {algo}: {getattr(config, name)!r} != {value!r}"


def test_the_pipeline_flags_reach_its_config():
    hints = typing.get_type_hints(PipelineConfig)
    argv, expected = ["pipeline"], {}
    for item in dataclasses.fields(PipelineConfig):
        default = item.default if item.default is not dataclasses.MISSING else None
        text, value = _value_for(item.name, hints[item.name], default)
        if item.name == "active_query":
            text, value = "random", "random"
        argv += [f"--{item.name.replace('_', '-')}", text]
        expected[item.name] = value
    config = PipelineConfig(**config_values(PipelineConfig, build_parser().parse_args(argv)))
    assert {name: getattr(config, name) for name in expected} == expected


def test_help_shows_each_fields_docstring_default_and_the_tasks(capsys):
    with pytest.raises(SystemExit):
        build_parser("dqn").parse_args(["train", "--algo", "dqn", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--learning-starts" in text and "Env steps of ε-greedy acting before the first update. (default: 1000)" in text
    assert "reach_flag, follow_line" in text and "{paper,fast,fine}" in text
    assert field_docs(DQNConfig)["double_q"].startswith("Double DQN targets")


def test_a_config_file_sets_fields_and_flags_override_it(tmp_path):
    path = tmp_path / "a3c.json"
    path.write_text(json.dumps({"task": "grid5", "lr": 0.003, "workers": 4, "gamma": 0.95}))
    args = build_parser("a3c").parse_args(["train", "--algo", "a3c", "--config", str(path), "--workers", "2"])
    config = train_config(args)
    assert isinstance(config, A3CConfig) and (config.task, config.lr, config.workers, config.gamma) == ("grid5", 0.003, 2, 0.95)


def test_a_config_file_with_an_unknown_field_is_refused(tmp_path):
    path = tmp_path / "typo.json"
    path.write_text(json.dumps({"task": "grid5", "learnig_rate": 0.1}))
    args = build_parser("dqn").parse_args(["train", "--algo", "dqn", "--config", str(path)])
    with pytest.raises(ValueError, match="learnig_rate is not a field of DQNConfig"):
        train_config(args)


def test_a_flag_of_another_algorithm_is_refused_not_ignored():
    with pytest.raises(SystemExit) as exited:  # --workers is A3C's, not DQN's
        build_parser("dqn").parse_args(["train", "--algo", "dqn", "--task", "grid5", "--workers", "4"])
    assert exited.value.code == 2


def test_choices_come_from_the_configs():
    assert NETS == ("paper", "fast", "fine") and QUERIES == ("entropy", "random", "dagger")
