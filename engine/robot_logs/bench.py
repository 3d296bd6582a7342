"""``python -m unilm_nav.engine.robot_logs.bench``: how long a robot's bag takes to become an episode.

A K = 5, 640 x 480 RGB-D episode (``synthetic_episode``'s b2z1 views, their RGB a smooth random texture
with 2 levels of sensor noise, so PNG and JPEG cost what a camera image costs) is written as a robot's bag
(``synthetic_bag``: 30 Hz colour and depth, ~4 s of driving between the five view poses, tf at
50-100 Hz, /odom) in each storage, then ``bag to-episode`` reads it (one pass over the bag, the five
frames read back, decoded, checked and saved); the time is that whole ``run(cfg)``, best and median
of ``--repeats``. Figures belong in docs/own_robot.md with this command, not here.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from .synthetic_bag import COMPRESSED_TOPIC, DEPTH_TOPICS, RGB_TOPIC, STORAGES, BagSpec, write_robot_bag

CASES = {"raw rgb8 + 16UC1": (RGB_TOPIC, "16UC1", None), "jpeg + 32FC1": (COMPRESSED_TOPIC, "32FC1", "jpeg")}


def camera_like_episode():
    """``synthetic_episode.make_episode("b2z1")`` with camera-like RGB instead of white noise (which no
    codec compresses): a random texture smooth over ~40 px plus +-2 levels of per-pixel noise."""
    import dataclasses

    import cv2
    import numpy as np

    from ..synthetic_episode import make_episode

    episode = make_episode("b2z1", num_views=5)
    rng = np.random.default_rng(0)
    observations = []
    for obs in episode.observations:
        height, width = obs.rgb.shape[:2]
        coarse = rng.uniform(0, 255, (height // 40 + 1, width // 40 + 1, 3)).astype(np.float32)
        smooth = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
        rgb = np.clip(smooth + rng.integers(-2, 3, smooth.shape), 0, 255).astype(np.uint8)
        observations.append(dataclasses.replace(obs, rgb=rgb))
    return dataclasses.replace(episode, observations=tuple(observations))


def run(repeats: int = 5, storages=STORAGES, workdir: str | None = None) -> list[dict]:
    from .to_episode import BagEpisodeConfig, read_episode, write_episode

    episode = camera_like_episode()
    root = Path(workdir or tempfile.mkdtemp(prefix="unilm-nav-bag-bench-"))
    rows = []
    try:
        for storage in storages:
            for case, (rgb_topic, depth, compressed) in CASES.items():
                spec = BagSpec(
                    storage=storage,
                    rgb_encoding=None if compressed else "rgb8",
                    compressed_format=compressed,
                    depth_encodings=(depth,),
                    dwell_frames=14,
                    move_frames=10,
                )
                bag = root / f"{storage}-{depth}" if storage != "ros1" else root / f"{storage}-{depth}.bag"
                written = write_robot_bag(episode, bag, spec)
                size_mb = sum(f.stat().st_size for f in ([bag] if bag.is_file() else bag.iterdir())) / 1e6
                cfg = BagEpisodeConfig(
                    bag=str(bag),
                    rgb_topic=rgb_topic,
                    depth_topic=DEPTH_TOPICS[depth],
                    out=str(root / "episode"),
                    object_name="cup",
                    receptacle_name="table",
                    robot="b2z1",
                    stride=written.stride,
                    overwrite=True,
                )
                read_s, read_cpu_s, write_s = [], [], []
                for _ in range(repeats):
                    start, start_cpu = time.perf_counter(), time.process_time()
                    report = read_episode(cfg)
                    middle, middle_cpu = time.perf_counter(), time.process_time()
                    write_episode(cfg, report)
                    read_s.append(middle - start)
                    read_cpu_s.append(middle_cpu - start_cpu)
                    write_s.append(time.perf_counter() - middle)
                rows.append(
                    {
                        "storage": storage,
                        "case": case,
                        "bag_mb": round(size_mb, 1),
                        "messages": written.messages,
                        "read_best_s": min(read_s),
                        "read_median_s": statistics.median(read_s),
                        "read_cpu_median_s": statistics.median(read_cpu_s),
                        "write_median_s": statistics.median(write_s),
                    }
                )
                shutil.rmtree(bag) if bag.is_dir() else bag.unlink()
    finally:
        if workdir is None:
            shutil.rmtree(root, ignore_errors=True)
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--storage", action="append", choices=STORAGES, help="default: all three")
    args = parser.parse_args(argv)
    print(
        "| storage | topics | bag | bag -> checked Episode: best / median (CPU median) | save_episode: median |"
    )
    print("| --- | --- | --- | --- | --- |")
    for row in run(args.repeats, tuple(args.storage or STORAGES)):
        print(
            f"| {row['storage']} | {row['case']} | {row['bag_mb']} MB, {row['messages']} messages | "
            f"{row['read_best_s'] * 1e3:.0f} / {row['read_median_s'] * 1e3:.0f} ms ({row['read_cpu_median_s'] * 1e3:.0f} ms) | "
            f"{row['write_median_s'] * 1e3:.0f} ms |"
        )


if __name__ == "__main__":
    main()
