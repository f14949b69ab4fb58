"""The robot's model as data: profiles (joint dynamics, gains, loop timing, contact, cube pose,
sensor noise) that the simulator builds its scene from and ``calibrate`` fits.

    from phypush_data.robot import default_profile, load_profile
    p = default_profile().replace(speed_scale=0.98)
    p.get("impedance_kp_nm_per_rad")            # (7,) array, joint1 first

numpy and the standard library only: importing it never loads MuJoCo.
"""
from phypush_data.robot.profile import (
    DEFAULT_PROFILE_PATH,
    PARAMETERS,
    PROFILE_FORMAT,
    ParameterSpec,
    ProfileError,
    RobotProfile,
    default_profile,
    load_profile,
    parse_profile,
    save_profile,
    vector_bounds,
    vector_labels,
)

__all__ = ["DEFAULT_PROFILE_PATH", "PARAMETERS", "PROFILE_FORMAT", "ParameterSpec", "ProfileError", "RobotProfile",
           "default_profile", "load_profile", "parse_profile", "save_profile", "vector_bounds", "vector_labels"]
