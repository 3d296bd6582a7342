"""The reader's default frames and tolerances, in a module that imports nothing, so ``command.py``
can show them in ``--help`` without loading numpy or rosbags."""

# RGB and depth of one frame: a 30 Hz camera's two streams sit a few ms apart. It must stay under half the
# frame period (16.7 ms at 30 Hz): any wider and every RGB frame finds some depth frame, however far off.
SYNC_TOLERANCE_S = 0.010
TF_NEAREST_TOLERANCE_S = 0.1  # a stamp this far before the first / after the last tf sample takes that sample
TF_MAX_GAP_S = 1.0  # two tf samples further apart are not interpolated across
DEFAULT_WORLD_FRAMES = ("map", "odom")  # the first one the tf tree has
DEFAULT_BASE_FRAME = "base_link"
