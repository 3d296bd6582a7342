"""The public Python API: load a model once, run episodes built from arrays, read goals (``docs/own_robot.md``).

Why a facade: a user's program should not need to know that a run takes a backend registry, a
``BackendConfig``, a preset, a ``Pipeline`` and a fallback for the 'thinking' stage, nor which of
our modules hold them. :class:`Navigator` wraps exactly those pieces (it re-implements none) and
stamps each result with the episode's world frame and newest stamp, so ``result.nav_goal()`` is
ready for nav2. Everything is re-exported from ``unilm_nav`` (the package's ``__init__``), the one
place to import from; other modules are private by convention.

    from unilm_nav import Navigator, Task, View, make_episode
    nav = Navigator.load()                                  # the embedded default model
    episode = make_episode(Task("pick", "mug", "table"), "stretch", [View(rgb, depth, K, T_world_cam, pose)])
    goal = nav.run(episode).nav_goal()                      # None if the episode failed
"""

from __future__ import annotations

from collections.abc import Sequence

from .api_inputs import goal_header
from .backends.base import Backend
from .episode import Episode, EpisodeError
from .pipeline import Pipeline
from .pipeline_config import PipelineConfig, get_preset
from .pipeline_result import PipelineResult


class Navigator:
    """A loaded model (one backend) and a pipeline preset; ``run`` / ``run_batch`` reuse both.

    Build it with :meth:`load`, or from a ``Pipeline`` you made yourself. Use it as a context
    manager (or call :meth:`close`) to free the model's memory.
    """

    def __init__(self, pipeline: Pipeline):
        if not isinstance(pipeline, Pipeline):
            raise TypeError(
                f"Navigator needs a Pipeline (or use Navigator.load), got {type(pipeline).__name__}"
            )
        self.pipeline = pipeline

    @classmethod
    def load(
        cls,
        model: str | None = None,
        *,
        backend: str = "transformers",
        preset: str | PipelineConfig = "default",
        answers: str | None = None,
        adapter: str | None = None,
        device: str = "auto",
        max_batch_size: int = 8,
        base_url: str | None = None,
        api_key_env: str | None = None,
        request_timeout_s: float | None = None,
        max_retries: int | None = None,
        max_in_flight: int | None = None,
    ) -> Navigator:
        """Load ``model`` (a registry name, a local Hugging Face id or a directory; default: the embedded
        model) into ``backend`` (``transformers``, ``vllm``, or ``replay`` with an ``answers`` file;
        ``engine.backends.BACKENDS`` lists them all).

        ``backend="openai"`` runs nothing here: it is a client of the server at ``base_url``
        (``unilm-nav serve`` or ``vllm serve``), ``model`` the served model's name (default: the
        server's first), ``api_key_env`` the environment variable holding its bearer token, and
        ``request_timeout_s`` / ``max_retries`` / ``max_in_flight`` as ``unilm-nav run``'s flags of
        those names (``docs/serve.md``). They are refused with any other backend.

        ``preset`` is a pipeline preset name (``unilm_nav.engine.pipeline_config.PRESETS``) or a
        ``PipelineConfig``; the embedded model's own recommendation (its ``unilm_nav.json``) is
        ``preset="zoom_snap_repair", backend="transformers-pointer"``. Errors name the missing
        checkpoint or bad setting.
        """
        from unilm_nav.checkpoints.registry import DEFAULT_MODEL

        from .backend_flags import OPENAI, ClientSettings
        from .backends import BackendConfig, create_backend

        client = ClientSettings(
            base_url=base_url,
            api_key_env=api_key_env,
            request_timeout_s=request_timeout_s,
            max_retries=max_retries,
            max_in_flight=max_in_flight,
        ).check(backend, python=True)
        config = preset if isinstance(preset, PipelineConfig) else get_preset(preset)
        if model is None:
            model = "" if backend in ("replay", OPENAI) else DEFAULT_MODEL
        served = create_backend(
            backend,
            client.apply(
                BackendConfig(
                    model=model,
                    answers=answers,
                    adapter=adapter,
                    device=device,
                    max_batch_size=max_batch_size,
                )
            ),
        )
        backends: dict[str, Backend] = {"default": served}
        if any(key == "thinking" for _, key in config.stage_backends):
            backends["thinking"] = (
                served  # as `unilm-nav run` without --thinking-model: one model for every stage
            )
        return cls(Pipeline(backends, config))

    @property
    def preset(self) -> str:
        return self.pipeline.config.name

    def run(self, episode: Episode) -> PipelineResult:
        """One episode; the result's ``nav_goal()`` is in the episode's world frame, with its newest stamp."""
        return self.run_batch([episode])[0]

    def run_batch(self, episodes: Sequence[Episode]) -> list[PipelineResult]:
        """Several episodes, each stage one batched model call; results in the episodes' order.

        A stage that cannot answer fails that episode's result (``result.ok`` false, ``failure`` says
        why), never the batch; malformed input raises ``EpisodeError`` before the model runs."""
        episodes = list(episodes)
        for k, episode in enumerate(episodes):
            if not isinstance(episode, Episode):
                raise EpisodeError(
                    "Navigator.run_batch",
                    f"episodes[{k}]",
                    f"must be an Episode (make_episode or load_episode), got {type(episode).__name__}",
                )
        headers = [goal_header(episode) for episode in episodes]
        results = self.pipeline.run_batch(episodes)
        for result, header in zip(results, headers):
            result.world_frame, result.stamp = header.world_frame, header.stamp
        return results

    def close(self) -> None:
        for backend in {id(b): b for b in self.pipeline.backends.values()}.values():
            backend.close()

    def __enter__(self) -> Navigator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
