"""`unilm-nav serve` as a user starts it (a subprocess, replay backend), and /metrics as Prometheus reads it."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import httpx
from unilm_nav.engine.cli import build_parser


def test_serve_is_a_command_with_safe_defaults():
    args = build_parser().parse_args(["serve"])
    assert (args.host, args.token_env) == ("127.0.0.1", None)
    assert args.handler is not None


def test_serve_command_starts_answers_and_stops(tmp_path):
    answers = tmp_path / "answers.jsonl"
    answers.write_text(
        json.dumps({"_meta": {"grammar": "qwen3-vl", "arch": "qwen3_vl"}})
        + "\n"
        + json.dumps({"stage": "generic", "text": '{"ID": 1}'})
        + "\n"
    )
    env = dict(os.environ, UNILM_NAV_SERVE_TEST_TOKEN="s3cret")
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "unilm_nav.engine.cli",
            "serve",
            "--backend",
            "replay",
            "--answers",
            str(answers),
            "--model",
            "",
            "--served-model-name",
            "replayed",
            "--port",
            "0",
            "--token-env",
            "UNILM_NAV_SERVE_TEST_TOKEN",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        line = process.stdout.readline()  # the first line names the URL; bounded by the subprocess' own start
        match = re.search(r"on (http://127\.0\.0\.1:\d+)", line)
        assert match, (line, process.stderr.read() if process.poll() is not None else "")
        url, auth = match.group(1), {"Authorization": "Bearer s3cret"}
        deadline = time.monotonic() + 30
        while True:
            try:
                if httpx.get(url + "/health", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline
            time.sleep(0.05)
        listed = httpx.get(url + "/v1/models", headers=auth, timeout=5).json()["data"][0]
        assert listed["id"] == "replayed" and listed["unilm_nav"]["arch"] == "qwen3_vl"
        body = {
            "model": "replayed",
            "messages": [{"role": "user", "content": "which view?"}],
            "max_tokens": 8,
        }
        answer = httpx.post(url + "/v1/chat/completions", json=body, headers=auth, timeout=10).json()
        assert answer["choices"][0]["message"]["content"] == '{"ID": 1}'
        text = httpx.get(url + "/metrics", headers=auth, timeout=5).text
        assert 'unilm_nav_serve_requests_total{route="/v1/chat/completions",status="200"} 1' in text
        assert "# TYPE unilm_nav_serve_batch_size histogram" in text
        assert 'unilm_nav_serve_batch_size_bucket{le="+Inf"} 1' in text
    finally:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(10)
    assert process.returncode == 0, process.stderr.read()
