"""A body scaled from its height: segment lengths, joint heights, widths, capsule radii and the
Plug-in Gait subject measurements (docs/simulator-body.md lists every figure and its source).

Lengths are fractions of body height H from Winter, Biomechanics and Motor Control of Human
Movement (4th ed. 2009), Figure 4.1, after Drillis & Contini (1966). Capsule radii follow from
Winter's Table 4.1 (Dempster 1955) segment masses and densities: each capsule holds its
segment's volume. Body mass comes from an assumed body-mass index.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Winter (2009) Fig. 4.1, fractions of body height.
THIGH = 0.245
SHANK = 0.246
ANKLE_HEIGHT = 0.039  # ankle joint centre above the sole
HIP_HEIGHT = 0.530  # greater trochanter, taken as the hip joint centre height
SHOULDER_HEIGHT = 0.818
CHIN_HEIGHT = 0.870
UPPER_ARM = 0.186
FOREARM = 0.146
HAND = 0.108
FOOT_LENGTH = 0.152
SHOULDER_WIDTH = 0.259  # biacromial
# Winter (2009) Table 4.1 (Dempster): segment mass / body mass, and density in kg/m^3.
SEGMENT_MASS_AND_DENSITY = {
    "thigh": (0.100, 1050.0),
    "shank": (0.0465, 1090.0),
    "foot": (0.0145, 1100.0),
    "upper_arm": (0.028, 1070.0),
    "forearm": (0.016, 1130.0),
    "hand": (0.006, 1160.0),
    "trunk": (0.497, 1030.0),
    "head": (0.081, 1110.0),
}
BODY_MASS_INDEX_KG_M2 = 22.5  # (assumed) a healthy adult
# Pelvis landmarks: Bell, Pedersen & Brand (1990) place the hip joint centre at 19% posterior,
# 30% inferior and 36% lateral of the mid-ASIS point, in inter-ASIS widths.
INTER_ASIS = 0.140  # of H (assumed; PiG_Motion3_FF.c3d: 245 mm at 1.76 m)
HJC_POSTERIOR, HJC_INFERIOR, HJC_LATERAL = 0.19, 0.30, 0.36
PELVIS_DEPTH = 0.090  # ASIS to PSIS, of H (assumed; PiG_Motion3_FF.c3d: 158 mm at 1.76 m)
PSIS_HALF_WIDTH = 0.025  # of H (assumed: the dimples about 9 cm apart)
PSIS_ABOVE_ASIS = 0.016  # of H (assumed: about 10 degrees of anterior pelvic tilt)
# Plug-in Gait subject measurements (assumed; PiG_Motion3_FF.c3d: 70 and 102 mm at 1.76 m).
ANKLE_WIDTH = 0.040
KNEE_WIDTH = 0.058
MARKER_DIAMETER_M = 0.014  # the common Vicon marker
# Foot landmarks along the foot, as fractions of its length from the heel (assumed).
ANKLE_ALONG_FOOT = 0.25
BALL_ALONG_FOOT = 0.73  # the first-to-fifth metatarsal heads
TOE_MARKER_HEIGHT_M = 0.035  # dorsum over the second metatarsal head (assumed)
# Trunk joints (assumed): SpineBase a little above the hip joint centres, the neck joint
# halfway from the shoulders to the chin, the head joint in the middle of the head.
SPINE_BASE_ABOVE_HIPS = 0.020
SHOULDER_JOINT_INSET_M = 0.025  # shoulder joint centre medial of the acromion


@dataclass(frozen=True)
class Anthropometry:
    height_m: float
    mass_kg: float
    thigh_m: float
    shank_m: float
    ankle_height_m: float
    hip_height_m: float
    spine_base_height_m: float
    shoulder_height_m: float
    neck_height_m: float
    head_height_m: float  # the head joint, mid-head
    shoulder_half_width_m: float  # joint centre from the midline
    upper_arm_m: float
    forearm_m: float
    hand_m: float
    foot_length_m: float
    inter_asis_m: float
    ankle_width_m: float
    knee_width_m: float
    marker_diameter_m: float
    radii_m: dict[str, float]  # capsule radius per segment name (thigh, shank, ...)

    @property
    def leg_m(self) -> float:
        return self.thigh_m + self.shank_m

    @property
    def hip_half_width_m(self) -> float:
        return HJC_LATERAL * self.inter_asis_m

    def pig_measurements_mm(self) -> dict[str, float]:
        """PROCESSING parameters as Vicon Nexus writes them (mm, kg)."""
        return {
            "Height": 1000 * self.height_m, "Bodymass": self.mass_kg,
            "InterAsisDistance": 1000 * self.inter_asis_m,
            "LKneeWidth": 1000 * self.knee_width_m, "RKneeWidth": 1000 * self.knee_width_m,
            "LAnkleWidth": 1000 * self.ankle_width_m, "RAnkleWidth": 1000 * self.ankle_width_m,
            "MarkerDiameter": 1000 * self.marker_diameter_m,
        }


def anthropometry(height_m: float) -> Anthropometry:
    h = float(height_m)
    if not 1.0 <= h <= 2.3:
        raise ValueError(f"body height {h} m is outside 1.0-2.3 m")
    mass_kg = BODY_MASS_INDEX_KG_M2 * h * h
    trunk_m = (SHOULDER_HEIGHT - HIP_HEIGHT - SPINE_BASE_ABOVE_HIPS) * h
    neck_height = 0.5 * (SHOULDER_HEIGHT + CHIN_HEIGHT) * h
    head_height = 0.5 * (CHIN_HEIGHT + 1.0) * h
    capsule_lengths_m = {
        "thigh": THIGH * h, "shank": SHANK * h, "upper_arm": UPPER_ARM * h,
        "forearm": FOREARM * h, "hand": HAND * h, "trunk": trunk_m,
        "head": head_height - neck_height,
        "foot": BALL_ALONG_FOOT * FOOT_LENGTH * h,
    }
    radii = {name: capsule_radius_m(fraction * mass_kg / density, capsule_lengths_m[name])
             for name, (fraction, density) in SEGMENT_MASS_AND_DENSITY.items()}
    # The foot capsule runs from the heel's centre of curvature, one radius in front of the
    # heel, to the ball: one more pass with that shorter axis.
    foot_fraction, foot_density = SEGMENT_MASS_AND_DENSITY["foot"]
    radii["foot"] = capsule_radius_m(foot_fraction * mass_kg / foot_density,
                                     capsule_lengths_m["foot"] - radii["foot"])
    return Anthropometry(
        height_m=h, mass_kg=mass_kg, thigh_m=THIGH * h, shank_m=SHANK * h,
        ankle_height_m=ANKLE_HEIGHT * h, hip_height_m=HIP_HEIGHT * h,
        spine_base_height_m=(HIP_HEIGHT + SPINE_BASE_ABOVE_HIPS) * h,
        shoulder_height_m=SHOULDER_HEIGHT * h, neck_height_m=neck_height,
        head_height_m=head_height,
        shoulder_half_width_m=0.5 * SHOULDER_WIDTH * h - SHOULDER_JOINT_INSET_M,
        upper_arm_m=UPPER_ARM * h, forearm_m=FOREARM * h, hand_m=HAND * h,
        foot_length_m=FOOT_LENGTH * h, inter_asis_m=INTER_ASIS * h,
        ankle_width_m=ANKLE_WIDTH * h, knee_width_m=KNEE_WIDTH * h,
        marker_diameter_m=MARKER_DIAMETER_M, radii_m=radii,
    )


def capsule_radius_m(volume_m3: float, axis_length_m: float) -> float:
    """The radius r of a capsule (cylinder of length L with hemispherical caps) of the given
    volume: pi r^2 L + 4/3 pi r^3 = V."""
    roots = np.roots([4.0 / 3.0 * np.pi, np.pi * axis_length_m, 0.0, -volume_m3])
    real = roots[np.isreal(roots)].real
    return float(real[real > 0][0])
