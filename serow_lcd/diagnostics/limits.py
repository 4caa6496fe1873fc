"""The thresholds of ``serow-lcd check``, in one place (``docs/checks.md`` explains each).

None of them is tuned to one log: each is a physical or engineering bound with its reason beside it. Levels:
above a ``*_WARN_*`` value a finding is a warning (the estimate runs, but read the message), above an
``*_ERROR_*`` value it is an error (the estimate would be wrong or could not run).
"""
from __future__ import annotations

from ..geometry.frames import GRAVITY_M_S2  # noqa: F401  (re-exported: the one gravity constant)

# ----------------------------------------------------------------------------------------------- streams
# Minimum sample rates (Hz), from the median period so that jitter and gaps do not move them. The IMU drives
# the propagation: below 100 Hz a walking gait's impacts and swing dynamics alias. Joints and F/T feed the
# contact decision and the kinematic update at each step: 50 Hz leaves ten samples per 0.2 s double support.
MIN_RATE_HZ = {"base_imu": 100.0, "joints": 50.0, "ft": 50.0, "foot_imu": 50.0, "mocap": 20.0,
               "ground_truth": 20.0, "labels": 20.0}
RATE_TOLERANCE = 0.05          # a stream may run this fraction below its minimum (a 100 Hz clock read at 99.5 Hz)
RATE_RATIO_WARN = 0.5          # IMU or F/T slower than this fraction of the joints' rate: stale propagation/contacts
JITTER_WARN = 0.25             # std of the sample period (gaps excluded) over its median
GAP_FACTOR = 5.0               # a gap: a stream silent for more than this many median periods (as `serow-lcd info`)
GAP_ERROR_S = 1.0              # a gap of a required stream longer than this: the filter would run blind
COVERAGE_TOL_S = 0.5           # a stream that starts later / ends earlier than the others by more than this
OVERLAP_MIN_S = 1.0            # two streams that share less than this span: on different clocks

# ------------------------------------------------------------------------------------------------ grid
# The consistency checks resample the joints onto a uniform grid and run forward kinematics at every point.
GRID_MAX_RATE_HZ = 200.0       # finer than this buys no precision (sub-sample peak fit) and costs FK time
GRID_MIN_RATE_HZ = 50.0
GRID_MAX_SAMPLES = 120_000     # long logs are analysed on a coarser grid (never below GRID_MIN_RATE_HZ)
DIFF_SPANS_S = (0.02, 0.05, 0.1)   # angular rates from kinematics: central differences over each span (the
                               # gyro box-filtered over the same span: same delay, zero); the best-correlated wins
MOCAP_DIFF_SPANS_S = (0.05, 0.1)   # the same for mocap orientations (mm-level noise)

# ------------------------------------------------------------------------------------------------ stance
STILL_WINDOW_S = 0.5           # still: over this window the accelerometer's std is small relative to its mean
STILL_ACCEL_REL_STD = 0.01     # 0.1 m/s^2 at 1 g: well above IMU noise, below any step or sway of a gait
STILL_MIN_S = 1.0              # less still time than this: gravity and weight come from whole-run means
STANCE_LOAD_FRACTION = 0.3     # a foot carries this fraction of the measured standing force: it stands
SINGLE_SUPPORT_SHARE = 0.8     # one foot carries this share of the total: single support
STANCE_SETTLE_S = 0.05        # kinematic rates only where the same foot stood this long before and after
                               # (a foot that just landed or is about to lift still rolls)
SWING_HEIGHT_M = 0.02          # a foot this much higher than the other (along the vertical): it swings
MIN_SWING_S = 0.5              # less single support than this: the feet-swap check does not apply

# --------------------------------------------------------------------------------------------------- clocks
OFFSET_WARN_S = 0.005          # a clock offset above this is reported (1 cm of base travel at 2 m/s)
OFFSET_ERROR_S = 0.025         # above this it is an error (see bench/bench_checks.py for its cost on the EKF)
MAX_OFFSET_S = 2.0             # offsets searched within +-this (and within a quarter of the run)
OFFSET_CHUNK_SEARCH_S = 0.1    # per-quarter residual offsets (for the standard error) searched within +-this
XCORR_TIE = 0.05               # another correlation peak within this of the best: the offset is ambiguous
XCORR_PLAUSIBLE = 0.1          # a rival peak within this of the best is tried with the vectors too
XCORR_RIVAL_SEP_S = 0.1        # ... if at least this far from the best peak (a gait period away, typically)
MIN_XCORR = 0.5                # a peak correlation below this: the offset cannot be measured on this log
MIN_RATE_RMS_RAD_S = 0.02      # less angular motion than this: offsets, gyro scale and mount not measurable

# ---------------------------------------------------------------------------------------------------- IMU
MOUNT_WARN_DEG = 3.0           # the IMU mount rotation the data measure, against the config's
MOUNT_ERROR_DEG = 10.0         # a gravity tilt of 10 deg leaks 1.7 m/s^2 into the horizontal
ACCEL_SCALE_WARN = 0.05        # |a| at rest off 1 g by more than this fraction: calibration or scale
ACCEL_IN_G_RANGE = (0.5, 2.0)  # |a| at rest in this range of *units* (not m/s^2): the accelerometer is in g
GYRO_SCALE_WARN = 0.2          # gyro against kinematic rates: scale off 1 by more than this fraction
DEG_SCALE_RANGE = (40.0, 80.0)  # a scale in this range against rad (57.3 = 180/pi): the values are in degrees
MOCAP_VERTICAL_WARN_DEG = 5.0  # the mocap's vertical against the flat-sole kinematics'

# ----------------------------------------------------------------------------------------------------- F/T
FT_FRAME_WARN_DEG = 30.0       # mean stance force off the sole normal by more than this: frame suspect
FT_FRAME_ERROR_DEG = 60.0      # ... by more than this: wrong frame (beyond 120 deg: the sign is flipped)
FT_SWAP_AGREE_ERROR = 0.2      # the loaded F/T is the kinematically lower foot in less than this share: swapped
FT_SWAP_AGREE_WARN = 0.7
MASS_WARN_FRACTION = 0.10      # standing force against the model's weight
MASS_ERROR_FRACTION = 0.5      # half the weight missing (or 50 % extra): a dead or mis-scaled sensor

# -------------------------------------------------------------------------------------------------- joints
JOINT_DEG_RAD = 6.2832         # a revolute joint beyond +-2 pi rad: degrees
JOINT_LIMIT_MARGIN_RAD = 0.1   # a joint beyond its URDF limits by more than this
VELOCITY_SCALE_WARN = 0.2      # joint velocities against the derivative of the positions

# -------------------------------------------------------------------------------------------------- mocap
MOCAP_VEL_SPAN_S = 0.2        # base velocities for the units check: differences over this span (mocap noise)
MOCAP_SCALE_WARN = 0.2         # mocap base motion against the kinematic base motion over stance
MOCAP_MIN_MOTION_M_S = 0.005   # less kinematic base speed (RMS) than this: the scale cannot be measured
MOCAP_MAX_HEIGHT_M = 5.0       # a base higher than this, or faster than MOCAP_MAX_SPEED_M_S: not metres
MOCAP_MAX_SPEED_M_S = 5.0
