"""The server's wire formats: an OpenAI chat-completions body to a ``Request`` and a ``Generation`` back,
and a last-mile episode from JSON with base64 arrays. Every refusal is a :class:`RequestProblem`
with the HTTP status and a message naming the field.

Chat completions: one ``user`` message (and optionally one ``system``) whose content is a string or
a list of ``{"type": "image_url", "image_url": {"url": "data:image/png;base64,..."}}`` and
``{"type": "text", "text": ...}`` parts; images go first in the prompt, in their order, as the
engine renders every request. Remote image URLs are refused: the server fetches nothing. The
grammar comes in vLLM's fields (``structured_outputs`` with ``grammar`` / ``json`` / ``regex``, or
the older ``guided_grammar`` / ``guided_json`` / ``guided_regex``); ``thinking_budget``, ``stage``
and ``request_id`` are ours (the openai backend sends them, so a request runs here as in-process).

Last mile (``POST /v1/last-mile``), the API's ``make_episode`` arguments as JSON::

    {"task": {"kind": "pick", "object_name": "mug", "receptacle_name": "table", "instruction": ""},
     "robot": "stretch", "world_frame": "map", "episode_id": "ep-1",
     "views": [{"rgb": "<base64 PNG>", "depth": "<base64 .npy (float metres or uint16 mm) or 16-bit PNG (mm)>",
                "intrinsics": {"fx": ..., "fy": ..., "cx": ..., "cy": ...} or [[3x3]],
                "T_world_cam": [[4x4]], "base_pose": [x, y, theta], "stamp": [sec, nanosec] or seconds}, ...]}
"""

from __future__ import annotations

import base64
import binascii
import io
import time
import uuid
from typing import Any

import numpy as np

from ..types import Generation, Grammar, Request, SamplingParams

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
NPY_MAGIC = b"\x93NUMPY"


class RequestProblem(Exception):
    """A request the server refuses: ``status`` (400, 401, 413, 429, ...) and what was wrong."""

    def __init__(self, status: int, message: str, kind: str = "invalid_request_error"):
        self.status, self.message, self.kind = status, message, kind
        super().__init__(message)

    def to_dict(self) -> dict:
        return {"error": {"message": self.message, "type": self.kind, "code": self.status}}


class Limits:
    """Per-request bounds: pixels per image (413) and images per request (413)."""

    def __init__(self, max_image_pixels: int, max_images: int):
        self.max_image_pixels, self.max_images = int(max_image_pixels), int(max_images)


def _b64(text: Any, where: str) -> bytes:
    if not isinstance(text, str):
        raise RequestProblem(400, f"{where}: must be a base64 string, got {type(text).__name__}")
    try:
        return base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError) as error:
        raise RequestProblem(400, f"{where}: not valid base64 ({error})") from None


def decode_image(data: bytes, limits: Limits, where: str, mode: str = "RGB") -> np.ndarray:
    """A PNG/JPEG as an array; its size is checked from the header, before any pixel is decoded."""
    from PIL import Image, UnidentifiedImageError

    try:
        image = Image.open(io.BytesIO(data))
    except (UnidentifiedImageError, OSError, Image.DecompressionBombError) as error:
        raise RequestProblem(400, f"{where}: not a readable image ({error})") from None
    width, height = image.size
    if width * height > limits.max_image_pixels:
        raise RequestProblem(
            413,
            f"{where}: {width}x{height} is {width * height} pixels, over this server's limit of "
            f"{limits.max_image_pixels} (--max-image-pixels)",
            "request_too_large",
        )
    try:
        if mode == "RGB":
            return np.asarray(image.convert("RGB"), dtype=np.uint8)
        return np.asarray(image)
    except (OSError, ValueError) as error:
        raise RequestProblem(400, f"{where}: the image does not decode ({error})") from None


def _image_url(part: dict, limits: Limits, where: str) -> np.ndarray:
    value = part.get("image_url")
    url = value.get("url") if isinstance(value, dict) else value
    if not isinstance(url, str) or not url.startswith("data:image/"):
        raise RequestProblem(
            400,
            f"{where}.image_url.url: must be a data:image/png;base64,... URL (the server "
            f"fetches nothing), got {str(url)[:60]!r}",
        )
    header, _, payload = url.partition(",")
    if not header.endswith(";base64"):
        raise RequestProblem(
            400, f"{where}.image_url.url: must be base64-encoded (data:image/png;base64,...)"
        )
    return decode_image(_b64(payload, f"{where}.image_url.url"), limits, where)


def _grammar(body: dict) -> Grammar | None:
    structured = body.get("structured_outputs")
    sources = []
    if isinstance(structured, dict):
        sources += [
            (kind, structured.get(key))
            for key, kind in (("grammar", "ebnf"), ("json", "json_schema"), ("regex", "regex"))
        ]
    elif structured is not None:
        raise RequestProblem(400, 'structured_outputs: must be an object such as {"grammar": EBNF}')
    sources += [
        (kind, body.get(key))
        for key, kind in (
            ("guided_grammar", "ebnf"),
            ("guided_json", "json_schema"),
            ("guided_regex", "regex"),
        )
    ]
    given = [(kind, value) for kind, value in sources if value is not None]
    if len(given) > 1:
        raise RequestProblem(400, "give one output constraint (grammar, json or regex), not several")
    if not given:
        return None
    kind, value = given[0]
    if kind == "json_schema" and isinstance(value, str):
        import json

        try:
            value = json.loads(value)
        except ValueError as error:
            raise RequestProblem(400, f"json schema: not JSON ({error})") from None
    if (kind == "json_schema" and not isinstance(value, dict)) or (
        kind != "json_schema" and not isinstance(value, str)
    ):
        raise RequestProblem(400, f"{kind} constraint: wrong type {type(value).__name__}")
    return Grammar(kind, value)


def _number(body: dict, key: str, default, kind=float, low=None):
    value = body.get(key, default)
    if value is None:
        return default
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or (kind is int and value != int(value))
    ):
        raise RequestProblem(400, f"{key}: must be a number, got {value!r}")
    if low is not None and value < low:
        raise RequestProblem(400, f"{key}: must be >= {low}, got {value!r}")
    return kind(value)


def chat_request(body: Any, limits: Limits) -> Request:
    """A ``Request`` from a chat-completions body (the module docstring), or a ``RequestProblem``."""
    if not isinstance(body, dict):
        raise RequestProblem(400, "the body must be a JSON object")
    if body.get("stream"):
        raise RequestProblem(400, "stream: streaming is not offered; send stream=false")
    if _number(body, "n", 1, int) != 1:
        raise RequestProblem(400, "n: only n=1 is offered")
    messages = body.get("messages")
    if not isinstance(messages, list) or not messages:
        raise RequestProblem(400, "messages: must be a non-empty list")
    system, user = None, None
    for index, message in enumerate(messages):
        role = message.get("role") if isinstance(message, dict) else None
        if role == "system" and system is None and user is None and isinstance(message.get("content"), str):
            system = message["content"]
        elif role == "user" and user is None:
            user = message.get("content")
        else:
            raise RequestProblem(
                400,
                f"messages[{index}]: one optional system message (text) and one user message are "
                f"offered, got role {role!r} here",
            )
    if user is None:
        raise RequestProblem(400, "messages: no user message")
    parts = [{"type": "text", "text": user}] if isinstance(user, str) else user
    if not isinstance(parts, list):
        raise RequestProblem(400, "messages[].content: must be a string or a list of parts")
    images, texts = [], []
    for index, part in enumerate(parts):
        where = f"user content[{index}]"
        kind = part.get("type") if isinstance(part, dict) else None
        if kind == "image_url":
            if len(images) >= limits.max_images:
                raise RequestProblem(
                    413, f"{where}: more than {limits.max_images} images (--max-images)", "request_too_large"
                )
            images.append(_image_url(part, limits, where))
        elif kind == "text" and isinstance(part.get("text"), str):
            texts.append(part["text"])
        else:
            raise RequestProblem(400, f"{where}: must be a text or image_url part, got {str(part)[:80]!r}")
    max_tokens = body.get("max_completion_tokens", body.get("max_tokens"))
    sampling = SamplingParams(
        temperature=_number(body, "temperature", 0.0, low=0.0),
        top_p=_number(body, "top_p", 1.0),
        top_k=max(0, _number(body, "top_k", 0, int)),
        repetition_penalty=_number(body, "repetition_penalty", 1.0),
        max_new_tokens=_number({"m": max_tokens}, "m", 128, int, low=1),
        thinking_budget=_number(body, "thinking_budget", SamplingParams().thinking_budget, int, low=0),
        seed=_number(body, "seed", 0, int),
    )
    try:
        return Request(
            text="\n".join(texts),
            images=tuple(images),
            stage=str(body.get("stage", "generic")),
            sampling=sampling,
            grammar=_grammar(body),
            system=system,
            request_id=str(body.get("request_id", "")),
        )
    except ValueError as error:
        raise RequestProblem(400, str(error)) from None


def _sizes(sizes) -> list[list[int]]:
    return [[s.width, s.height] for s in sizes]


def chat_response(generation: Generation, model: str) -> dict:
    """The OpenAI chat-completion object, with what our client checks under ``unilm_nav``."""
    reading = getattr(generation, "reading", None)  # what a pointer-head backend read besides the text
    return {
        "id": f"chatcmpl-{uuid.uuid4().hex}",
        "object": "chat.completion",
        "created": int(time.time()),
        "model": model,
        "choices": [
            {
                "index": 0,
                "message": {"role": "assistant", "content": generation.text},
                "finish_reason": generation.finish_reason,
                "logprobs": None,
            }
        ],
        "usage": {
            "prompt_tokens": generation.prompt_tokens,
            "completion_tokens": generation.completion_tokens,
            "total_tokens": generation.prompt_tokens + generation.completion_tokens,
        },
        "unilm_nav": {
            "original_sizes": _sizes(generation.original_sizes),
            "resized_sizes": _sizes(generation.resized_sizes),
            "model_time_s": generation.model_time_s,
            "sampling": generation.sampling,
            "reading": None
            if reading is None
            else {
                "point": None if reading.point is None else list(reading.point),
                "view": reading.view,
                "source": reading.source,
            },
        },
    }


def _depth(data: bytes, limits: Limits, where: str) -> np.ndarray:
    if data.startswith(NPY_MAGIC):
        try:
            array = np.load(io.BytesIO(data), allow_pickle=False)
        except (ValueError, OSError) as error:
            raise RequestProblem(400, f"{where}: not a readable .npy ({error})") from None
        if array.ndim == 2 and array.size > limits.max_image_pixels:
            raise RequestProblem(
                413,
                f"{where}: {array.shape[1]}x{array.shape[0]} is over this server's limit of "
                f"{limits.max_image_pixels} pixels",
                "request_too_large",
            )
        return array
    if data.startswith(PNG_MAGIC):
        array = decode_image(data, limits, where, mode="raw")
        if (
            array.dtype.kind in "iu"
            and array.dtype != np.uint16
            and array.size
            and 0 <= array.min() <= array.max() < 65536
        ):
            array = array.astype(np.uint16)  # PIL reads a 16-bit PNG as 32-bit integers ("I")
        return array
    raise RequestProblem(
        400, f"{where}: must be a base64 .npy (float metres or uint16 mm) or a 16-bit PNG (mm)"
    )


def last_mile_episode(body: Any, limits: Limits):
    """An ``Episode`` from the last-mile JSON (the module docstring), checked by the API's ``make_episode``."""
    from ..api_inputs import View, make_episode
    from ..episode import EpisodeError, Task

    if not isinstance(body, dict):
        raise RequestProblem(400, "the body must be a JSON object")
    views = body.get("views")
    if not isinstance(views, list) or not views:
        raise RequestProblem(400, "views: must be a non-empty list, oldest first")
    if len(views) > limits.max_images:
        raise RequestProblem(
            413,
            f"views: {len(views)} views, over this server's limit of {limits.max_images}",
            "request_too_large",
        )
    task = body.get("task")
    try:
        if not isinstance(task, dict):
            raise EpisodeError(
                "request", "task", f"must be an object with kind, object_name, receptacle_name; got {task!r}"
            )
        built = []
        for k, view in enumerate(views):
            if not isinstance(view, dict):
                raise RequestProblem(400, f"views[{k}]: must be an object")
            missing = [
                key for key in ("rgb", "depth", "intrinsics", "T_world_cam", "base_pose") if key not in view
            ]
            if missing:
                raise RequestProblem(400, f"views[{k}]: missing {', '.join(missing)}")
            built.append(
                View(
                    rgb=decode_image(_b64(view["rgb"], f"views[{k}].rgb"), limits, f"views[{k}].rgb"),
                    depth=_depth(_b64(view["depth"], f"views[{k}].depth"), limits, f"views[{k}].depth"),
                    intrinsics=view["intrinsics"],
                    T_world_cam=view["T_world_cam"],
                    base_pose=view["base_pose"],
                    stamp=view.get("stamp"),
                )
            )
        return make_episode(
            Task(
                **{
                    key: task.get(key, "")
                    for key in ("kind", "object_name", "receptacle_name", "instruction")
                }
            ),
            str(body.get("robot", "")),
            built,
            world_frame=body.get("world_frame", "map"),
            episode_id=str(body.get("episode_id", "")),
        )
    except EpisodeError as error:
        raise RequestProblem(400, str(error), "invalid_episode") from None
    except (TypeError, ValueError) as error:
        raise RequestProblem(400, f"episode: {error}", "invalid_episode") from None


def _b64_png(array: np.ndarray) -> str:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="PNG")
    return base64.b64encode(buffer.getvalue()).decode("ascii")


def encode_episode(episode, depth: str = "npy") -> dict:
    """The last-mile JSON of an ``Episode`` (what a robot-side client sends; ``last_mile_episode`` reads it).

    ``depth="npy"`` sends float32 metres exactly; ``"png"`` 16-bit millimetres (0.5 mm steps, far smaller)."""
    from ..api_inputs import EXTRAS_STAMPS, EXTRAS_WORLD_FRAME

    if depth not in ("npy", "png"):
        raise ValueError(f"depth must be 'npy' or 'png', got {depth!r}")
    stamps = (episode.extras or {}).get(EXTRAS_STAMPS)
    views = []
    for k, obs in enumerate(episode.observations):
        if depth == "npy":
            buffer = io.BytesIO()
            np.save(buffer, obs.depth.astype(np.float32), allow_pickle=False)
            depth_text = base64.b64encode(buffer.getvalue()).decode("ascii")
        else:
            valid = np.isfinite(obs.depth) & (obs.depth > 0)
            depth_text = _b64_png(
                np.where(valid, np.round(np.nan_to_num(obs.depth) * 1000.0), 0).astype(np.uint16)
            )
        views.append(
            {
                "rgb": _b64_png(obs.rgb),
                "depth": depth_text,
                "intrinsics": obs.intrinsics.to_dict(),
                "T_world_cam": np.asarray(obs.T_world_cam).tolist(),
                "base_pose": list(obs.base_pose),
                "stamp": stamps[k] if stamps else None,
            }
        )
    task = episode.task
    return {
        "task": {
            "kind": task.kind,
            "object_name": task.object_name,
            "receptacle_name": task.receptacle_name,
            "instruction": task.instruction,
        },
        "robot": episode.robot,
        "world_frame": (episode.extras or {}).get(EXTRAS_WORLD_FRAME, "map"),
        "episode_id": episode.episode_id,
        "views": views,
    }
