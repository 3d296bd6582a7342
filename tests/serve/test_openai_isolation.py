"""One request the server refuses on its own merits fails alone in the openai client, as it does in the
in-process backends (issue 28, item 4): the others in the same ``generate`` keep their answers."""

from __future__ import annotations

import dataclasses

from unilm_nav.engine.types import Request, SamplingParams


def test_a_prompt_past_the_context_fails_alone_and_the_rest_answer(client, reference, stage_requests):
    good = stage_requests["view_selection"]
    too_long = Request(text="word " * 9000, sampling=SamplingParams(max_new_tokens=8), stage="affordance")
    answers = client.generate([good, too_long, good])
    expected = reference.generate([good])[0]
    assert [a.text for a in (answers[0], answers[2])] == [expected.text] * 2
    assert not answers[0].error and not answers[2].error
    failed = answers[1]
    assert failed.finish_reason == "error" and failed.text == ""
    assert "HTTP 400" in failed.error and "8192" in failed.error, failed.error


def test_a_server_refusal_of_everyone_is_still_raised(served, client, stage_requests):
    """Only a refusal of the one request is isolated: a wrong token (401) stops the batch."""
    import pytest
    from unilm_nav.engine.backends import BackendConfig, create_backend
    from unilm_nav.engine.backends.openai_backend import ServerRequestError

    backend = create_backend(
        "openai", BackendConfig(base_url=served.url, api_key_env=client.config.api_key_env)
    )
    try:
        backend.http.headers["Authorization"] = "Bearer wrong"
        with pytest.raises(ServerRequestError) as caught:
            backend.generate(
                [stage_requests["view_selection"], dataclasses.replace(stage_requests["affordance"])]
            )
        assert caught.value.status == 401
    finally:
        backend.close()
