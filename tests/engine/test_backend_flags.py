"""The openai backend's flags (``engine/backend_flags.py``) in every command that builds a backend:
refused by name where they do not fit, and, against a real ``unilm-nav serve`` on 127.0.0.1 (the
replay backend behind a bearer token), carried into the backend of ``run``, its stage models and
``Navigator.load``, whose answers then equal the in-process replay backend's."""

from __future__ import annotations

import json
import os
import secrets

import pytest
from unilm_nav.engine.backend_flags import BackendFlagError, ClientSettings
from unilm_nav.engine.cli import build_parser, main

TOKEN_ENV = "UNILM_NAV_TEST_FLAGS_TOKEN"
POSE = {"x": 0.5, "y": 0.8, "theta": 0.3, "arm_reach": 0.4, "arm_lift": 0.9}
STAGES = [
    ("view_selection", '{"ID": 3}'),
    ("affordance", '[{"point_2d": [250, 750], "label": "cup"}]'),
    ("base_pose", json.dumps(POSE)),
    ("generic", "a served answer"),
]
# the commands that build a backend, with what each needs besides the backend flags
COMMANDS = {
    "run": ["run", "EPISODE"],
    "eval": ["eval", "--out", "OUT"],
    "demo": ["demo", "--out", "OUT"],
    "generate": ["generate", "--model", "m", "--prompt", "hello"],
}


def _answers(path, copies: int = 40) -> str:
    """Stage-keyed answers for ``copies`` episodes of the synthetic scene (one server serves several tests)."""
    rows = [{"_meta": {"grammar": "qwen3-vl", "arch": "qwen3_vl"}}]
    rows += [{"stage": stage, "text": text} for _ in range(copies) for stage, text in STAGES]
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return str(path)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    from unilm_nav.engine.backends import BackendConfig, create_backend
    from unilm_nav.engine.serve.app import create_app
    from unilm_nav.engine.serve.config import ServeConfig
    from unilm_nav.engine.serve.server import start_in_thread

    answers = _answers(tmp_path_factory.mktemp("served") / "answers.jsonl")
    token = secrets.token_hex(8)
    os.environ[TOKEN_ENV] = token
    backend = create_backend("replay", BackendConfig(answers=answers))
    running = start_in_thread(
        create_app(
            backend,
            ServeConfig(backend="replay", answers=answers, served_model_name="replayed", batch_window_ms=5),
            token,
        )
    )
    yield running
    running.stop()
    os.environ.pop(TOKEN_ENV, None)


@pytest.fixture(scope="module")
def episode_dir(tmp_path_factory):
    from unilm_nav.engine.episode import save_episode
    from unilm_nav.engine.synthetic_episode import make_episode

    return str(save_episode(make_episode("stretch", "pick"), tmp_path_factory.mktemp("episode") / "episode"))


def _args(command: str, tmp_path, *extra) -> list[str]:
    return [
        a.replace("EPISODE", str(tmp_path)).replace("OUT", str(tmp_path / "out")) for a in COMMANDS[command]
    ] + list(extra)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_openai_without_base_url_and_base_url_without_openai_are_refused(command, tmp_path, capsys):
    assert main(_args(command, tmp_path, "--backend", "openai")) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--backend openai needs --base-url http://HOST:PORT" in err
    assert main(_args(command, tmp_path, "--backend", "replay", "--base-url", "http://127.0.0.1:9")) == 2
    err = capsys.readouterr().err
    assert (
        err.count("\n") == 1
        and "--base-url: only for --backend openai" in err
        and "not --backend replay" in err
    )
    assert main(_args(command, tmp_path, "--backend", "openai", "--base-url", "127.0.0.1:8000")) == 2
    assert "expected an http:// or https:// URL" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # refused before any work


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize(
    "flag,value",
    [
        ("--max-in-flight", "0"),
        ("--max-retries", "-1"),
        ("--request-timeout-s", "0"),
        ("--request-timeout-s", "nan"),
    ],
)
def test_numeric_server_flags_are_refused_at_parse_time(command, flag, value, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args(
            _args(command, tmp_path, "--backend", "openai", "--base-url", "http://x", flag, value)
        )
    assert exit_info.value.code == 2 and f"argument {flag}" in capsys.readouterr().err


def test_other_server_flags_without_openai_are_named(tmp_path, capsys):
    assert main(["run", str(tmp_path), "--api-key-env", "X", "--max-in-flight", "2"]) == 2
    assert "--api-key-env, --max-in-flight: only for --backend openai" in capsys.readouterr().err
    assert (
        main(["eval", "--baseline", "oracle", "--backend", "openai", "--base-url", "http://x", "--out", "o"])
        == 2
    )
    assert "--baseline oracle runs no model: drop --base-url" in capsys.readouterr().err
    assert (
        main(["demo", "--base-url", "http://x", "--out", str(tmp_path / "o")]) == 2
    )  # the recommended backend
    assert "pass --backend openai" in capsys.readouterr().err


def test_run_flags_reach_the_backend_and_stage_models(server, episode_dir, tmp_path):
    from unilm_nav.engine.backend_flags import client_settings_from_args
    from unilm_nav.engine.run_command import RunConfig, build_backends

    args = build_parser().parse_args(
        [
            "run",
            episode_dir,
            "--backend",
            "openai",
            "--base-url",
            server.url,
            "--api-key-env",
            TOKEN_ENV,
            "--request-timeout-s",
            "7.5",
            "--max-retries",
            "1",
            "--max-in-flight",
            "3",
            "--stage-model",
            "base_pose=replayed",
        ]
    )
    client = client_settings_from_args(args, args.backend)
    backends = build_backends(
        RunConfig(
            episode_dir=episode_dir, backend="openai", client=client, stage_models=tuple(args.stage_model)
        )
    )
    try:
        assert set(backends) == {"default", "model:replayed"}
        for backend in backends.values():
            assert backend.name == "openai" and backend.model_name == "replayed"
            assert (backend.config.base_url, backend.config.api_key_env) == (server.url, TOKEN_ENV)
            assert (
                backend.config.request_timeout_s,
                backend.config.max_retries,
                backend.config.max_in_flight,
            ) == (7.5, 1, 3)
            assert backend.http.timeout.read == 7.5 and backend.pool._max_workers == 3
    finally:
        for backend in backends.values():
            backend.close()


def test_run_on_the_server_equals_the_in_process_replay(server, episode_dir, tmp_path, capsys):
    answers = _answers(tmp_path / "answers.jsonl", copies=1)
    assert (
        main(
            [
                "run",
                episode_dir,
                "--backend",
                "replay",
                "--answers",
                answers,
                "--out",
                str(tmp_path / "local"),
                "--no-picture",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "run",
                episode_dir,
                "--backend",
                "openai",
                "--base-url",
                server.url,
                "--api-key-env",
                TOKEN_ENV,
                "--out",
                str(tmp_path / "served"),
                "--no-picture",
            ]
        )
        == 0
    )
    local, served = (
        json.loads((tmp_path / name / "result.json").read_text()) for name in ("local", "served")
    )
    assert served["status"] == local["status"] == "ok"
    for key in ("selected_view", "affordance_pixel", "target_world", "world_pose", "nav_goal"):
        assert served[key] == local[key], key
    saved = json.loads((tmp_path / "served" / "config.json").read_text())["run"]
    assert saved["client"]["base_url"] == server.url and saved["model"] == ""  # the server's first model
    capsys.readouterr()
    # a stage model the server does not serve: named, which shows the stage backend went to that server
    assert (
        main(
            [
                "run",
                episode_dir,
                "--backend",
                "openai",
                "--base-url",
                server.url,
                "--api-key-env",
                TOKEN_ENV,
                "--stage-model",
                "affordance=other-model",
                "--out",
                str(tmp_path / "x"),
                "--no-picture",
            ]
        )
        == 2
    )
    assert "serves ['replayed'], not 'other-model'" in capsys.readouterr().err
    # the token travels in the variable --api-key-env names; without it the server answers 401
    assert (
        main(
            [
                "run",
                episode_dir,
                "--backend",
                "openai",
                "--base-url",
                server.url,
                "--out",
                str(tmp_path / "x"),
                "--no-picture",
            ]
        )
        == 2
    )
    assert "HTTP 401" in capsys.readouterr().err
    assert (
        main(
            [
                "run",
                episode_dir,
                "--backend",
                "openai",
                "--base-url",
                server.url,
                "--api-key-env",
                "UNSET_VAR_FOR_TEST",
                "--out",
                str(tmp_path / "x"),
                "--no-picture",
            ]
        )
        == 2
    )
    assert "--api-key-env UNSET_VAR_FOR_TEST: that environment variable is not set" in capsys.readouterr().err


def test_generate_on_the_server(server, capsys):
    assert (
        main(
            [
                "generate",
                "--backend",
                "openai",
                "--base-url",
                server.url,
                "--api-key-env",
                TOKEN_ENV,
                "--model",
                "replayed",
                "--prompt",
                "say something",
                "--max-retries",
                "0",
            ]
        )
        == 0
    )
    assert capsys.readouterr().out == "a served answer\n"


def test_navigator_load_takes_a_server(server, tmp_path):
    from unilm_nav.engine.api import Navigator
    from unilm_nav.engine.synthetic_episode import make_episode

    episode = make_episode("stretch", "pick")
    with Navigator.load(backend="replay", answers=_answers(tmp_path / "answers.jsonl", copies=1)) as local:
        expected = local.run(episode)
    with Navigator.load(
        backend="openai", base_url=server.url, api_key_env=TOKEN_ENV, max_in_flight=2
    ) as remote:
        assert remote.pipeline.backends["default"].config.max_in_flight == 2
        result = remote.run(episode)
    assert result.ok and (result.selected_view, result.affordance_pixel) == (
        expected.selected_view,
        expected.affordance_pixel,
    )
    assert result.world_pose == expected.world_pose
    with pytest.raises(BackendFlagError, match=r"base_url: only for backend='openai'.*not backend='replay'"):
        Navigator.load(backend="replay", answers="a.jsonl", base_url=server.url)
    with pytest.raises(BackendFlagError, match=r"backend='openai' needs base_url"):
        Navigator.load(backend="openai")


def test_client_settings_apply_only_what_was_given():
    from unilm_nav.engine.backends import BackendConfig

    config = ClientSettings(base_url="http://h:1", max_retries=0).apply(
        BackendConfig(model="m", max_in_flight=5)
    )
    assert (config.base_url, config.max_retries, config.max_in_flight, config.request_timeout_s) == (
        "http://h:1",
        0,
        5,
        300.0,
    )
    assert ClientSettings().apply(BackendConfig()) == BackendConfig()
