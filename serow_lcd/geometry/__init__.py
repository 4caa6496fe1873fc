"""The bottom layer: SO(3) maths and quaternions (:mod:`.so3`, quaternions (x, y, z, w) as on disk, rotation
matrices in code), frames, gravity and the base-IMU mount (:mod:`.frames`). Imports nothing of the package."""
