"""The UniLM-Nav pipeline: view selection → affordance grounding → lifting → base pose → world goal.

The only module that knows every part (backends, formats, prompts, geometry, robots). It runs a
list of episodes stage by stage, so each stage is one batched backend call for all episodes; every
stage is timed and recorded, and a stage that cannot produce a usable answer after its retries ends
that episode with a typed failure in its result, never an exception.
"""

from __future__ import annotations

import collections
import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from . import prompts
from .backends.base import Backend
from .episode import Episode, Observation
from .formats import ImageGeometry, get_format
from .formats.types import PixelPoint
from .geometry import (
    DepthUnavailableError,
    heading_to_face,
    lift_pixel_to_base_frame,
    lift_pixel_to_base_frame_with_depth,
    lift_pixel_to_world,
    local_pose_to_world,
    transform_point,
    world_pose_to_local,
    world_to_base,
)
from .geometry.frames import base_pose_to_matrix
from .geometry.point_snap import snap_point
from .overlay import draw_red_dot, draw_view_id
from .pipeline_config import PipelineConfig
from .pipeline_result import PipelineResult, StageRecord
from .pose_check import OccupancyGrid, grid_from_depth, pose_problems
from .pose_repair import repair_pose
from .robots import RobotConfig
from .stage_asker import AnswerRecord, Question, ask
from .types import Generation, ImageSize, Request
from .zoom import zoomed_crop

Reobserve = Callable[[Episode, tuple[float, float, float]], Observation]


@dataclass
class _State:
    """One episode in flight."""

    episode: Episode
    result: PipelineResult
    view: int | None = None
    pixel: tuple[float, float] | None = None
    target_base: np.ndarray | None = None
    target_world: np.ndarray | None = None
    pose_answer: Any = None
    alive: bool = True
    robot: RobotConfig = field(init=False)

    def __post_init__(self) -> None:
        self.robot = self.episode.robot_config  # looked up by name once per episode, not per use

    @property
    def selected(self) -> Observation:
        return self.episode.observations[self.view]

    def fail(self, stage: str, reason: str) -> None:
        self.alive, self.result.status, self.result.failed_stage, self.result.failure = (
            False,
            "failed",
            stage,
            reason,
        )


def _geometry(image: np.ndarray, generation: Generation, index: int = 0) -> ImageGeometry:
    height, width = image.shape[:2]
    if index < len(generation.resized_sizes):
        size = generation.resized_sizes[index]
        return ImageGeometry(width, height, size.width, size.height)
    return ImageGeometry(width, height)


def _read_point(answer, generation: Generation, geometry: ImageGeometry):
    """``answer`` with its first point replaced by the backend's ``Reading.point`` (kept inside the
    image), when it has both; a box-only answer or a plain backend's keeps its own."""
    reading = generation.reading
    if reading is None or reading.point is None or not answer.points:
        return answer
    u = min(max(float(reading.point[0]), 0.0), float(geometry.width))
    v = min(max(float(reading.point[1]), 0.0), float(geometry.height))
    return dataclasses.replace(answer, points=(PixelPoint(u, v),) + tuple(answer.points[1:]))


def _read_view(view_id: int, generation: Generation, num_views: int) -> int:
    """The backend's ``Reading.view`` when it gave a valid one, else the parsed ``view_id``."""
    reading = generation.reading
    if reading is None or reading.view is None or not 0 <= reading.view < num_views:
        return view_id
    return int(reading.view)


def _reading_notes(generation: Generation) -> list[str]:
    """The stage record's note that the answer's point or view came from the backend's reading."""
    reading = generation.reading
    if reading is None:
        return []
    what = [name for name, value in (("point", reading.point), ("view", reading.view)) if value is not None]
    return [f"{' and '.join(what)} read by {reading.source or 'the backend'}"] if what else []


def _majority(values: list[int]) -> int:
    return collections.Counter(values).most_common(1)[0][0]


def _medoid(points: list[tuple[float, ...]]) -> tuple[float, ...]:
    array = np.asarray([p[:2] for p in points], dtype=np.float64)
    costs = np.linalg.norm(array[:, None, :] - array[None, :, :], axis=2).sum(axis=1)
    return points[int(np.argmin(costs))]


class Pipeline:
    """Runs episodes through the configured stages with one backend per stage."""

    def __init__(self, backends: Backend | Mapping[str, Backend], config: PipelineConfig = PipelineConfig()):
        self.backends = {"default": backends} if isinstance(backends, Backend) else dict(backends)
        self.config = config
        if "default" not in self.backends:
            raise KeyError(f"Pipeline needs a 'default' backend; got {sorted(self.backends)}")
        for stage, key in config.stage_backends:
            if key not in self.backends:
                raise KeyError(
                    f"stage {stage!r} is assigned backend {key!r}, but only {sorted(self.backends)} were given"
                )
        self.view_format = get_format("view-id")
        self.pose_format = get_format("base-pose")

    # -- plumbing ------------------------------------------------------------------------------
    def backend(self, stage: str) -> Backend:
        return self.backends[self.config.backend_key(stage)]

    def point_format(self, stage: str):
        return get_format(self.config.point_format or self.backend(stage).coordinate_format or "normalized")

    def _request(
        self, state: _State, stage: str, text: str, images: tuple, answer_format, num_views=None
    ) -> Request:
        constrained = self.config.constrained and not self.config.cot
        geometry = None
        if (
            constrained
            and answer_format is not None
            and answer_format.kind == "grounding"
            and len(images) == 1
        ):
            height, width = images[0].shape[:2]
            resized = self.backend(stage).resized_size(width, height)
            geometry = ImageGeometry.from_sizes(ImageSize(width, height), resized) if resized else None
        grammar = (
            answer_format.grammar(num_views=num_views, geometry=geometry)
            if constrained and answer_format is not None
            else None
        )
        return Request(
            text=text,
            images=images,
            stage=stage,
            sampling=self.config.sampling,
            grammar=grammar,
            request_id=f"{state.episode.episode_id}/{stage}",
        )

    def _ask(
        self, stage: str, states: list[_State], questions: list[Question], aggregate
    ) -> list[AnswerRecord]:
        records = ask(
            self.backend(stage),
            questions,
            self.config.max_retries,
            samples=self.config.self_consistency,
            aggregate=aggregate,
            temperature=self.config.self_consistency_temperature,
        )
        for state, record in zip(states, records):
            state.result.stages.append(self._stage_record(stage, record, record.value if record.ok else None))
            if not record.ok:
                state.fail(stage, record.error or "no usable answer")
        return records

    def _stage_record(self, stage: str, record: AnswerRecord, parsed) -> StageRecord:
        return StageRecord(
            name=stage,
            status="ok" if record.ok else "failed",
            raw_texts=record.raw_texts,
            parsed=parsed,
            error=record.error,
            retries=record.retries,
            latency_s=record.latency_s,
            model_time_s=record.model_time_s,
            backend=self.config.backend_key(stage),
            sampling=record.sampling,
            notes=list(record.notes),
        )

    def _point_question(self, s: _State, stage: str, text: str, image: np.ndarray, fmt) -> Question:
        """Ask for one point on ``image``; the record notes any coordinate clipped to its edge."""
        return Question(
            self._request(s, stage, text, (image,), fmt),
            parse=lambda g: self._pixel(fmt, g, image, 0),
            reminder=lambda e: prompts.format_reminder(fmt, e),
            notes=lambda g: list(fmt.parse(g.text, _geometry(image, g, 0)).clipped) + _reading_notes(g),
        )

    # -- stages --------------------------------------------------------------------------------
    def _select_views(self, states: list[_State]) -> None:
        if not self.config.view_selection:
            for s in states:
                s.view = s.episode.num_views - 1
                s.result.stages.append(StageRecord("view_selection", status="skipped", parsed=s.view))
            return
        questions = []
        for s in states:
            k = s.episode.num_views
            images = tuple(draw_view_id(o.rgb, i) for i, o in enumerate(s.episode.observations))
            text = prompts.view_selection_prompt(s.episode.task, k, self.view_format, cot=self.config.cot)
            questions.append(
                Question(
                    self._request(s, "view_selection", text, images, self.view_format, num_views=k),
                    parse=lambda g, k=k: _read_view(
                        self.view_format.parse(g.text, num_views=k).view_id, g, k
                    ),
                    reminder=lambda e, k=k: prompts.format_reminder(self.view_format, e, k),
                    notes=_reading_notes,
                )
            )
        for s, record in zip(states, self._ask("view_selection", states, questions, _majority)):
            if record.ok:
                s.view = int(record.value)

    def _ground_affordance(self, states: list[_State]) -> None:
        fmt = self.point_format("affordance")
        questions = []
        for s in states:
            image = s.selected.rgb
            text = prompts.affordance_prompt(s.episode.task, fmt, cot=self.config.cot)
            questions.append(self._point_question(s, "affordance", text, image, fmt))
        for s, record in zip(states, self._ask("affordance", states, questions, _medoid)):
            if record.ok:
                s.pixel = record.value
                s.result.affordance_raw = record.raw_texts[-1]

    def _zoom_affordance(self, states: list[_State]) -> None:
        """Ground the target again on the enlarged crop around the first point (``affordance_zoom``);
        best effort: a second answer that does not parse keeps the first point and the episode."""
        if not states:  # no leg of a zoomed task kind in this batch
            return
        fmt = self.point_format("affordance_zoom")
        questions, windows = [], []
        for s in states:
            crop, window = zoomed_crop(s.selected.rgb, *s.pixel, self.config.affordance_zoom)
            text = prompts.affordance_prompt(s.episode.task, fmt, cot=self.config.cot)
            questions.append(self._point_question(s, "affordance_zoom", text, crop, fmt))
            windows.append(window)
        records = ask(
            self.backend("affordance_zoom"),
            questions,
            self.config.max_retries,
            samples=self.config.self_consistency,
            aggregate=_medoid,
            temperature=self.config.self_consistency_temperature,
        )
        for s, window, record in zip(states, windows, records):
            point = window.to_original(*record.value[:2]) if record.ok else None
            s.result.stages.append(
                self._stage_record("affordance_zoom", record, list(point) if point else None)
            )
            if point is not None:
                s.pixel = (float(point[0]), float(point[1]))

    def _snap_affordance(self, states: list[_State]) -> None:
        """Move each point onto the object or free surface the depth view shows (``affordance_snap``);
        the stage record keeps the point before and after, and why it moved or did not."""
        for s in states:
            tic = time.perf_counter()
            view = s.selected
            try:
                snap = snap_point(
                    s.episode.task.kind,
                    *s.pixel,
                    view.depth,
                    view.intrinsics,
                    view.T_world_cam,
                    self.config.snap,
                )
            except ValueError as error:  # a point outside the view: lifting reports it
                s.result.stages.append(
                    StageRecord(
                        "affordance_snap",
                        status="skipped",
                        error=str(error),
                        latency_s=time.perf_counter() - tic,
                    )
                )
                continue
            s.result.stages.append(
                StageRecord(
                    "affordance_snap",
                    parsed={"from": list(s.pixel), **snap.to_dict()},
                    latency_s=time.perf_counter() - tic,
                )
            )
            s.pixel = snap.pixel

    def _merged(self, states: list[_State]) -> None:
        fmt = self.point_format("merged")
        questions = []
        for s in states:
            k = s.episode.num_views
            images = tuple(draw_view_id(o.rgb, i) for i, o in enumerate(s.episode.observations))
            text = prompts.merged_view_affordance_prompt(
                s.episode.task, k, self.view_format, fmt, cot=self.config.cot
            )

            def parse(g, s=s, k=k):
                view = self.view_format.parse(g.text, num_views=k).view_id
                return (view, *self._pixel(fmt, g, s.episode.observations[view].rgb, view))

            request = Request(
                text=text,
                images=images,
                stage="merged",
                sampling=self.config.sampling,
                grammar=self._merged_grammar(fmt, k),
                request_id=f"{s.episode.episode_id}/merged",
            )
            questions.append(
                Question(request, parse=parse, reminder=lambda e: prompts.format_reminder(fmt, e))
            )
        aggregate = lambda values: _medoid([(u, v, view) for view, u, v in values])  # noqa: E731
        for s, record in zip(states, self._ask("merged", states, questions, aggregate)):
            if record.ok:
                u, v, view = record.value
                s.view, s.pixel = int(view), (u, v)
                s.result.affordance_raw = record.raw_texts[-1]

    def _merged_grammar(self, fmt, num_views: int):
        if not self.config.constrained or self.config.cot:
            return None
        from .grammar_ops import concat_grammars

        return concat_grammars([self.view_format.grammar(num_views=num_views), fmt.grammar()])

    @staticmethod
    def _pixel(fmt, generation: Generation, image: np.ndarray, index: int) -> tuple[float, float]:
        geometry = _geometry(image, generation, index)
        point: PixelPoint = _read_point(
            fmt.parse(generation.text, geometry), generation, geometry
        ).target_point()
        return float(point.u), float(point.v)

    def _lift(self, states: list[_State]) -> None:
        for s in states:
            obs = s.selected
            tic = time.perf_counter()
            try:
                lifted = lift_pixel_to_base_frame_with_depth(
                    *s.pixel, obs.depth, obs.intrinsics, obs.T_base_cam, window=self.config.depth_window
                )
            except (DepthUnavailableError, ValueError) as error:
                why = error.to_dict() if isinstance(error, DepthUnavailableError) else None
                s.result.stages.append(
                    StageRecord(
                        "lifting",
                        status="failed",
                        parsed=why,
                        error=str(error),
                        latency_s=time.perf_counter() - tic,
                    )
                )
                s.fail("lifting", str(error))
                continue
            s.target_base = lifted.point
            s.target_world = transform_point(obs.T_world_base, s.target_base)
            # How far the depth window widened (and over how many valid pixels) goes in the record:
            # a target filled in from around a depth hole is visible in result.json.
            depth = lifted.depth.to_dict() if lifted.depth is not None else {}
            s.result.stages.append(
                StageRecord(
                    "lifting",
                    parsed={"target_base": [float(v) for v in s.target_base], **depth},
                    latency_s=time.perf_counter() - tic,
                )
            )

    def _face(self, s: _State, x: float, y: float) -> float:
        return heading_to_face((x, y), s.target_base[:2], s.robot.arm.mount_angle)

    def _base_pose(self, states: list[_State], feedback: dict[int, str]) -> None:
        cfg = self.config
        if not cfg.last_mile:
            for s in states:
                s.result.local_pose = (0.0, 0.0, self._face(s, 0.0, 0.0))
                s.result.stages.append(
                    StageRecord("base_pose", status="skipped", parsed=list(s.result.local_pose))
                )
            return
        if not cfg.base_pose_reasoning:
            self._floor_point(states)
            return
        questions = []
        for s in states:
            image = draw_red_dot(s.selected.rgb, *s.pixel)
            text = prompts.base_pose_prompt(
                s.episode.task,
                s.robot,
                s.target_base,
                self.pose_format,
                cot=cfg.cot,
                feedback=feedback.get(id(s), ""),
                view=s.selected,
            )
            questions.append(
                Question(
                    self._request(s, "base_pose", text, (image,), self.pose_format),
                    parse=lambda g: self.pose_format.parse(g.text),
                    reminder=lambda e: prompts.format_reminder(self.pose_format, e),
                )
            )
        aggregate = lambda answers: _medoid([(a.x, a.y, a) for a in answers])[2]  # noqa: E731
        for s, record in zip(states, self._ask("base_pose", states, questions, aggregate)):
            if not record.ok:
                continue
            answer = s.pose_answer = record.value
            try:
                theta = (
                    answer.theta
                    if cfg.heading == "mllm" and answer.theta is not None
                    else self._face(s, answer.x, answer.y)
                )
            except ValueError as error:
                s.fail("base_pose", str(error))
                continue
            s.result.local_pose = (float(answer.x), float(answer.y), float(theta))

    def _floor_point(self, states: list[_State]) -> None:
        fmt = self.point_format("floor_point")
        questions = []
        for s in states:
            image = s.selected.rgb
            text = prompts.floor_point_prompt(s.episode.task, fmt, cot=self.config.cot)
            questions.append(self._point_question(s, "floor_point", text, image, fmt))
        for s, record in zip(states, self._ask("floor_point", states, questions, _medoid)):
            if not record.ok:
                continue
            obs = s.selected
            try:
                floor = lift_pixel_to_base_frame(
                    *record.value, obs.depth, obs.intrinsics, obs.T_base_cam, window=self.config.depth_window
                )
                s.result.local_pose = (float(floor[0]), float(floor[1]), self._face(s, floor[0], floor[1]))
            except (DepthUnavailableError, ValueError) as error:
                s.fail("floor_point", str(error))

    def _finish_pose(self, s: _State) -> None:
        """World pose, and the arm settings: the model's where given, else from the geometry."""
        obs = s.selected
        s.result.world_pose = local_pose_to_world(obs.T_world_base, *s.result.local_pose)
        goal_target = world_to_base(base_pose_to_matrix(*s.result.world_pose), s.target_world)
        answer = s.pose_answer
        reach = getattr(answer, "arm_reach", None)
        lift = getattr(answer, "arm_lift", None)
        s.result.arm_reach = float(reach) if reach is not None else s.robot.reach_of(goal_target)
        s.result.arm_lift = (
            float(lift) if lift is not None else float(s.target_world[2] + s.robot.arm.gripper_offset)
        )

    def _verify(self, states: list[_State], grids) -> list[_State]:
        """States whose pose fails the checks (their problems recorded); only these are re-asked."""
        rejected = []
        for s, grid in zip(states, grids):
            problems = pose_problems(s.robot, grid, s.result.world_pose, s.target_world)
            s.result.pose_problems = problems
            if problems:
                rejected.append(s)
        return rejected

    def _repair(self, states: list[_State], grids) -> None:
        """Replace each pose the checks reject by the nearest one that passes (``pose_repair``); the
        stage record keeps the model's pose and its problems."""
        for s, grid in zip(states, grids):
            tic = time.perf_counter()
            before = s.result.world_pose
            repair = repair_pose(
                s.robot,
                grid,
                before,
                s.target_world,
                self.config.repair,
                start_xy=s.episode.observations[-1].base_pose[:2],
            )
            s.result.stages.append(
                StageRecord(
                    "pose_repair",
                    parsed={"from": list(before), **repair.to_dict()},
                    latency_s=time.perf_counter() - tic,
                )
            )
            s.result.pose_problems = [] if repair.repaired else list(repair.problems)
            if not repair.repaired:
                continue
            s.result.world_pose = repair.pose_world
            s.result.local_pose = world_pose_to_local(s.selected.T_world_base, *repair.pose_world)
            goal_target = world_to_base(base_pose_to_matrix(*repair.pose_world), s.target_world)
            s.result.arm_reach = s.robot.reach_of(goal_target)  # the model's reach was for its own pose

    def _refine(self, states: list[_State], reobserve: Reobserve | None) -> None:
        if reobserve is None:
            for s in states:
                s.result.stages.append(
                    StageRecord(
                        "refinement", status="skipped", error="no re-observation source (offline episode)"
                    )
                )
            return
        fmt = self.point_format("refinement")
        views = [reobserve(s.episode, s.result.world_pose) for s in states]
        questions = [
            self._point_question(s, "refinement", prompts.affordance_prompt(s.episode.task, fmt), v.rgb, fmt)
            for s, v in zip(states, views)
        ]
        for s, view, record in zip(
            states, views, ask(self.backend("refinement"), questions, self.config.max_retries)
        ):
            stage = self._stage_record("refinement", record, record.value)
            s.result.stages.append(stage)
            if not record.ok:
                continue  # refinement is best effort: keep the first target
            try:
                s.target_world = lift_pixel_to_world(
                    *record.value, view.depth, view.intrinsics, view.T_world_cam
                )
            except (DepthUnavailableError, ValueError) as error:
                stage.status, stage.error = "failed", str(error)
                continue
            s.result.target_world = tuple(float(v) for v in s.target_world)
            goal_target = world_to_base(base_pose_to_matrix(*s.result.world_pose), s.target_world)
            s.result.arm_reach = s.robot.reach_of(goal_target)
            s.result.arm_lift = float(s.target_world[2] + s.robot.arm.gripper_offset)

    # -- entry points --------------------------------------------------------------------------
    def run(self, episode: Episode, **kwargs) -> PipelineResult:
        return self.run_batch([episode], **kwargs)[0]

    def run_batch(
        self,
        episodes: Sequence[Episode],
        reobserve: Reobserve | None = None,
        occupancy: Sequence[OccupancyGrid | None] | None = None,
        progress: Callable[[str], None] | None = None,
    ) -> list[PipelineResult]:
        """Run every episode; ``occupancy`` (per episode) replaces the depth-built map for verify_pose.
        ``progress`` is called with each stage's name as the stage starts (the commands' feedback)."""
        start = time.perf_counter()
        cfg = self.config
        step = progress or (lambda stage: None)
        states = [
            _State(
                e,
                PipelineResult(
                    episode_id=e.episode_id,
                    preset=cfg.name,
                    robot=e.robot,
                    task=dict(vars(e.task)),
                    prompt_version=prompts.PROMPT_VERSION,
                    pipeline_config=cfg.to_dict(),
                ),
            )
            for e in episodes
        ]
        alive = lambda: [s for s in states if s.alive]  # noqa: E731
        if cfg.merged_view_affordance:
            step("merged")
            self._merged(alive())
        else:
            step("view_selection")
            self._select_views(alive())
            step("affordance")
            self._ground_affordance(alive())
        if cfg.affordance_zoom > 1.0:
            step("affordance_zoom")
            self._zoom_affordance([s for s in alive() if s.episode.task.kind in cfg.affordance_zoom_tasks])
        if cfg.affordance_snap:
            step("affordance_snap")
            self._snap_affordance(alive())
        self._lift(alive())
        grids = self._grids(states, occupancy) if cfg.verify_pose or cfg.pose_repair else [None] * len(states)
        grid_of = {id(s): g for s, g in zip(states, grids)}
        step("base_pose")
        self._base_pose(alive(), {})
        for s in alive():
            self._finish_pose(s)
        if cfg.verify_pose and cfg.last_mile and cfg.base_pose_reasoning:
            step("verify_pose")
            rejected = self._verify(alive(), [grid_of[id(s)] for s in alive()])
            if rejected:
                feedback = {id(s): prompts.pose_feedback(s.result.pose_problems) for s in rejected}
                self._base_pose(rejected, feedback)
                for s in [s for s in rejected if s.alive]:
                    self._finish_pose(s)
                self._verify([s for s in rejected if s.alive], [grid_of[id(s)] for s in rejected if s.alive])
        if cfg.pose_repair and cfg.last_mile:
            step("pose_repair")
            self._repair(alive(), [grid_of[id(s)] for s in alive()])
        if cfg.affordance_refinement:
            step("refinement")
            self._refine(alive(), reobserve)
        elapsed = time.perf_counter() - start
        for s in states:
            r = s.result
            r.selected_view = s.view
            r.affordance_pixel = s.pixel
            if s.target_base is not None:
                r.target_base = tuple(float(v) for v in s.target_base)
                if r.target_world is None:
                    r.target_world = tuple(float(v) for v in s.target_world)
            r.total_latency_s = elapsed
        return [s.result for s in states]

    @staticmethod
    def _grids(states, occupancy):
        if occupancy is not None:
            return list(occupancy)
        return [
            grid_from_depth([(o.depth, o.intrinsics, o.T_world_cam) for o in s.episode.observations])
            for s in states
        ]
