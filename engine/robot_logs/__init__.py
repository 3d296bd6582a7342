"""Readers for the logs robots write: a ROS 1 / ROS 2 (sqlite3, MCAP) bag, or an episode of a LeRobot
dataset, to a standard episode folder.

``unilm-nav bag info BAG`` and ``unilm-nav bag to-episode BAG ...`` (``docs/own_robot.md``, "From a
robot's bag"). Read ``to_episode.py`` first, then ``frames_to_views.py`` (where the frame and pixel
conventions are converted). ``unilm-nav lerobot info DIR`` and ``unilm-nav lerobot to-episode DIR ...``
(``docs/own_robot.md``, "From a LeRobot dataset"): read ``lerobot_episode.py`` first.

| module | one line |
| --- | --- |
| ``defaults`` | the default frames and tolerances (imports nothing: ``--help`` shows them) |
| ``errors`` | ``BagError`` (a ``UserError``) and its kinds: topic, encoding, camera info, tf, sync |
| ``bag_reader`` | open a bag with rosbags' ``AnyReader``; one pass keeping image headers, camera infos, tf |
| ``images`` | pixels of ``sensor_msgs/Image`` / ``CompressedImage``: RGB, 16UC1 / 32FC1 / compressedDepth depth |
| ``tf_tree`` | ``/tf`` + ``/tf_static`` as a tree; ``lookup(target, source, stamp)`` interpolated as tf2 does |
| ``frames_to_views`` | chosen frames to the public API's ``View``: intrinsics from ``CameraInfo``, poses from tf |
| ``to_episode`` | ``run(BagEpisodeConfig)``: pair RGB and depth, choose K frames, write the episode |
| ``info`` | ``run_info(bag)``: topics, encodings and the tf tree |
| ``command`` | the ``unilm-nav bag`` subcommands |
| ``synthetic_bag`` | bags written from an episode as a robot's drivers write them (tests, benchmark) |
| ``bench`` | ``python -m unilm_nav.engine.robot_logs.bench``: a K = 5, 640 x 480 bag read into an episode |
| ``lerobot_format`` | a LeRobot dataset folder: ``meta/info.json`` checked, paths kept inside it, Parquet read (pyarrow) |
| ``lerobot_index`` | where an episode is: frame count, tasks, data file, video files (v2.0, v2.1, v3.0) |
| ``lerobot_frames`` | one episode's rows, numeric features, images and video frames (OpenCV) |
| ``lerobot_poses`` | what LeRobot lacks, supplied by the user: poses from named features, intrinsics |
| ``lerobot_episode`` | ``run(LeRobotEpisodeConfig)``: choose K frames, write the episode |
| ``lerobot_info`` | ``unilm-nav lerobot info DIR``: version, fps, counts, features |
| ``lerobot_errors`` | ``LeRobotError`` (a ``UserError``) and its kinds: feature, format, file, video |
| ``lerobot_command`` | the ``unilm-nav lerobot`` subcommands |
"""
