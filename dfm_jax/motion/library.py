"""The built-in library: 34 aibo dances authored as keyframe tables (DFM, Motion Design: 34 dances x 5 speeds =
170 clips of 6 s). The paper's dances are Sony's and not public; these are new dances in the same spirit.

Reading a table: each row is (time s, pose, ease, hold s); poses are degree offsets from the standing pose (see
`poses.py`: lift, kick, raise_paw, crouch, lean, rock, bow, head); eases are 'smooth' (flow through), 'ease'
(stop at the key) and 'accent' (a snap). Layers add, e.g. a head track over a body track. Every dance is a cycle
that returns to its first pose, so sampling wraps smoothly at any speed.

Speed augmentation: a speed-s clip shows dance time t * s at clip time t (s times faster, velocities x s),
wrapping at the dance's cycle. Aperiodic dances have cycles of >= 9 s, so a 6 s clip at speeds <= 1.5 shows
one non-repeating stretch of the dance; periodic ones repeat their short cycle. `clip.loop` is True only when
the 6 s clip holds a whole number of cycles (its end then joins its start without a jump).
"""

import functools

from dfm_jax import robot
from dfm_jax.motion.authoring import Dance, KeyTrack, keys
from dfm_jax.motion.clip import SPEEDS, MotionClip
from dfm_jax.motion.poses import ALL, FRONT, HOME, REAR, bow, crouch, head, kick, lean, lift, raise_paw, rock, unload
from dfm_jax.motion.authoring import combine as c

E, S, A = "ease", "smooth", "accent"


def _nods(t0: float, n: int, period: float, down: float, up: float, yaw: float = 0.0) -> list[tuple]:
  """n head nods starting at t0 (down, then up), yaw alternating sides: a rhythmic head phrase."""
  rows = []
  for i in range(n):
    side = yaw if i % 2 == 0 else -yaw
    rows += [(t0 + i * period, head(down, side), S), (t0 + (i + 0.5) * period, head(up, side), S)]
  return rows


def _dances() -> list[Dance]:
  out = []

  def dance(name, tag, description, *layers, cycle=0.0):
    out.append(Dance(name, tag, description, tuple(layers), cycle))

  # ----------------------------------------------------------------------------------------------------- periodic
  dance("rear_leg_alternate", "periodic",
        "Hind legs lift alternately, forelegs and head still (the paper's rear-leg dance, Fig. 4/8).",
        KeyTrack(keys((0.0, HOME, E, 0.1),
                      (0.6, c(crouch(["RL"], 45), RR_hip_roll=-8, RR_hip_pitch=-8), E, 0.3),
                      (1.4, HOME, E, 0.1),
                      (2.1, c(crouch(["RR"], 45), RL_hip_roll=-8, RL_hip_pitch=-8), E, 0.3)), 3.0, "body"))
  dance("head_bob", "periodic", "Head bobs on every beat with a side glance each bar; knees give a little.",
        KeyTrack(keys((0.0, crouch(ALL, 6), S), (0.375, HOME, S), (0.75, crouch(ALL, 6), S), (1.125, HOME, S)),
                 1.5, "body"),
        KeyTrack(keys(*_nods(0.0, 2, 0.75, -14, 4, yaw=12)), 1.5, "head"))
  dance("side_sway", "periodic", "Slow body sway left and right with a short hold each side; head counter-turns.",
        KeyTrack(keys((0.0, HOME, S), (0.6, lean("L", 14), E, 0.3), (1.5, HOME, S),
                      (2.1, lean("R", 14), E, 0.3)), 3.0, "body"),
        KeyTrack(keys((0.0, HOME, S), (0.6, head(5, -20), E, 0.3), (1.5, HOME, S),
                      (2.1, head(5, 20), E, 0.3)), 3.0, "head"))
  dance("bounce", "periodic", "Springy knee bounces, two per bar, the head nodding against them.",
        KeyTrack(keys((0.0, HOME, E), (0.35, crouch(ALL, 16), E), (0.75, HOME, E), (1.1, crouch(ALL, 10), E)),
                 1.5, "body"),
        KeyTrack(keys((0.0, head(-4), S), (0.35, head(10), S), (0.75, head(-4), S), (1.1, head(8, 8), S)),
                 1.5, "head"))
  dance("rock_forward_back", "periodic", "Whole body rocks forward and back over planted paws; head stays level.",
        KeyTrack(keys((0.0, HOME, S), (0.75, rock(12), E, 0.2), (1.5, HOME, S), (2.25, rock(-10), E, 0.2)),
                 3.0, "body"),
        KeyTrack(keys((0.0, HOME, S), (0.75, head(-8), E, 0.2), (1.5, HOME, S), (2.25, head(8), E, 0.2)),
                 3.0, "head"))
  dance("hip_wiggle", "periodic", "Quick rear wiggles side to side (tail-wag style), forelegs planted.",
        KeyTrack(keys((0.0, {"RL_hip_roll": 14, "RR_hip_roll": -7}, S),
                      (0.375, {"RL_hip_roll": -7, "RR_hip_roll": 14}, S)), 0.75, "rear"),
        KeyTrack(keys((0.0, head(0, -6), S), (0.375, head(0, 6), S)), 0.75, "head"))
  dance("march_in_place", "periodic", "Slow march: one paw at a time, rear-left, front-left, rear-right, front-right.",
        KeyTrack(keys((0.0, HOME, E), (0.4, lift("RL", 35), E, 0.1), (1.0, HOME, E),
                      (1.4, lift("FL", 35), E, 0.1), (2.0, HOME, E),
                      (2.4, lift("RR", 35), E, 0.1), (3.0, HOME, E),
                      (3.4, lift("FR", 35), E, 0.1)), 4.0, "body"),
        KeyTrack(keys((0.0, head(0, 8), S), (1.0, head(4, 8), S), (2.0, head(0, -8), S), (3.0, head(4, -8), S)),
                 4.0, "head"))
  dance("head_circle", "periodic", "Head draws slow circles while the body sways with it.",
        KeyTrack(keys((0.0, HOME, S), (0.5, lean("L", 6), S), (1.0, HOME, S), (1.5, lean("R", 6), S)), 2.0, "body"),
        KeyTrack(keys((0.0, head(12, 0), S), (0.5, head(0, 28), S), (1.0, head(-14, 0), S), (1.5, head(0, -28), S)),
                 2.0, "head"))
  dance("shoulder_shimmy", "periodic", "Fast alternating shoulder dips on the forelegs, head shimmying along.",
        KeyTrack(keys((0.0, c(crouch(["FL"], 14), crouch(["FR"], -4)), S),
                      (0.3, c(crouch(["FR"], 14), crouch(["FL"], -4)), S)), 0.6, "front"),
        KeyTrack(keys((0.0, head(-3, 10), S), (0.3, head(-3, -10), S)), 0.6, "head"))
  dance("nod_and_turn", "periodic", "Turns to the left, nods twice, turns to the right, nods twice.",
        KeyTrack(keys((0.0, HOME, S), (0.5, lean("L", 5), S), (1.5, HOME, S), (2.0, lean("R", 5), S)), 3.0, "body"),
        KeyTrack(keys((0.0, head(0, 35), E), (0.4, head(-14, 35), S), (0.7, head(4, 35), S), (1.0, head(-14, 35), S),
                      (1.5, head(0, -35), E), (1.9, head(-14, -35), S), (2.2, head(4, -35), S),
                      (2.5, head(-14, -35), S)), 3.0, "head"))
  dance("front_paddle", "periodic", "Forepaws paddle alternately forward in the air, one at a time, rear steady.",
        KeyTrack(keys((0.0, HOME, E), (0.45, raise_paw("FL", 45), S), (0.75, raise_paw("FL", 30), E),
                      (1.2, HOME, E), (1.65, raise_paw("FR", 45), S), (1.95, raise_paw("FR", 30), E)), 2.4, "body"),
        KeyTrack(keys((0.0, head(6), S), (1.2, head(6), S)), 2.4, "head"))
  dance("tail_up_bounce", "periodic", "Rear bounces while the front holds a low bow: a playful 'rear up' groove.",
        KeyTrack(keys((0.0, crouch(FRONT, 20), S), (0.3, c(crouch(FRONT, 20), crouch(REAR, 12)), S)), 0.75, "body"),
        KeyTrack(keys((0.0, head(-6, 0), S), (0.3, head(2, 0), S)), 0.75, "head"))

  # -------------------------------------------------------------------------------------------------------- mixed
  dance("paw_wave_left", "mixed",
        "Shifts weight, raises the front-left paw, waves it three times with head tilts, puts it down, pauses.",
        KeyTrack(keys((0.0, HOME, E, 0.2), (0.8, raise_paw("FL", 60), E),
                      (1.1, c(raise_paw("FL", 60), FL_knee=20, FL_hip_roll=8), S), (1.4, raise_paw("FL", 60), S),
                      (1.7, c(raise_paw("FL", 60), FL_knee=20, FL_hip_roll=8), S), (2.0, raise_paw("FL", 60), S),
                      (2.3, c(raise_paw("FL", 60), FL_knee=20, FL_hip_roll=8), S), (2.6, raise_paw("FL", 60), E),
                      (3.4, HOME, E)), 4.5, "body"),
        KeyTrack(keys((0.0, HOME, E, 0.3), (0.8, head(12, 15), E), (2.6, head(6, 5), S), (3.4, HOME, E)), 4.5, "head"))
  out.append(out[-1].mirrored("paw_wave_right", "Mirror image of paw_wave_left: the front-right paw waves."))
  dance("head_tempo_slowdown", "mixed",
        "Mostly head: quick nods that slow down bar by bar (fast, medium, slow), body nearly still (Fig. 9 style).",
        KeyTrack(keys((0.0, HOME, S), (4.0, crouch(ALL, 5), S)), 8.1, "body"),
        KeyTrack(keys(*_nods(0.0, 4, 0.6, -12, 4, yaw=6), *_nods(2.4, 3, 0.9, -16, 6, yaw=14),
                      *_nods(5.1, 2, 1.5, -22, 10, yaw=24)), 8.1, "head"))
  dance("head_tempo_shake", "mixed",
        "Mostly head: 'no-no' yaw shakes speeding up from slow to quick, then a pause and a proud chin-up accent.",
        KeyTrack(keys((0.0, HOME, S), (3.0, lean("L", 4), S)), 6.0, "body"),
        KeyTrack(keys((0.0, head(0, 0), S), (0.6, head(0, 35), S), (1.8, head(0, -35), S), (2.6, head(0, 28), S),
                      (3.2, head(-4, -28), S), (3.6, head(-4, 20), S), (3.9, head(-4, -20), S), (4.2, head(-4, 18), S),
                      (4.5, head(0, 0), E, 0.1), (5.1, head(20, 0), A, 0.4)), 6.0, "head"))
  dance("rear_kick_accent", "mixed", "Bounces twice, snaps the rear-right paw back (accent, hold), repeats on the left.",
        KeyTrack(keys((0.0, HOME, E), (0.3, crouch(ALL, 10), E), (0.6, HOME, E), (0.9, crouch(ALL, 10), E),
                      (1.3, unload("RR", 8), E), (1.9, kick("RR", 50, 8), A, 0.5), (3.0, HOME, E),
                      (3.3, crouch(ALL, 10), E), (3.6, HOME, E), (4.0, unload("RL", 8), E),
                      (4.6, kick("RL", 50, 8), A, 0.5)), 6.0, "body"),
        KeyTrack(keys((0.0, HOME, S), (1.5, HOME, E), (1.9, head(15, -10), A, 0.5), (3.0, HOME, S), (4.2, HOME, E),
                      (4.6, head(15, 10), A, 0.5)),
                 6.0, "head"))
  dance("sway_freeze", "mixed", "Sways left-right twice, then freezes with a sudden head snap to the side.",
        KeyTrack(keys((0.0, HOME, S), (0.5, lean("L", 12), S), (1.0, lean("R", 12), S), (1.5, lean("L", 12), S),
                      (2.0, lean("R", 12), E), (2.4, HOME, E, 1.0), (4.2, lean("L", 8), E, 0.5)), 6.0, "body"),
        KeyTrack(keys((0.0, HOME, S), (2.4, HOME, E), (2.7, head(8, 45), A, 0.8), (4.0, head(0, -20), E, 0.5),
                      (5.2, HOME, E)), 6.0, "head"))
  dance("wiggle_then_bow", "mixed", "Four quick hip wiggles, then a deep play bow held, and up again.",
        KeyTrack(keys((0.0, {"RL_hip_roll": 12, "RR_hip_roll": -6}, S), (0.35, {"RL_hip_roll": -6, "RR_hip_roll": 12}, S),
                      (0.7, {"RL_hip_roll": 12, "RR_hip_roll": -6}, S), (1.05, {"RL_hip_roll": -6, "RR_hip_roll": 12}, S),
                      (1.4, HOME, E), (2.3, bow(34), E, 1.2), (4.4, HOME, E), (5.0, HOME, E)), 6.0, "body"),
        KeyTrack(keys((0.0, head(0, 5), S), (0.7, head(0, -5), S), (1.4, HOME, E), (4.4, head(10), E)), 6.0, "head"))
  dance("paw_tap", "mixed", "Front-right paw taps the floor three times, a pause, then front-left taps twice.",
        KeyTrack(keys((0.0, HOME, E), (0.4, unload("FR"), E), (0.7, lift("FR", 30), E), (1.0, unload("FR"), E),
                      (1.3, lift("FR", 30), E), (1.6, unload("FR"), E), (1.9, lift("FR", 30), E),
                      (2.3, HOME, E, 0.5), (3.1, unload("FL"), E), (3.4, lift("FL", 30), E), (3.7, unload("FL"), E),
                      (4.0, lift("FL", 30), E)), 4.5, "body"),
        KeyTrack(keys((0.0, HOME, S), (0.7, head(-15, -15), E), (2.3, HOME, E, 0.5), (3.4, head(-15, 15), E)),
                 4.5, "head"))
  dance("shake_off", "mixed", "Stands still, then a burst of fast body shimmy like shaking off water, and settles.",
        KeyTrack(keys((0.0, HOME, E, 1.0), (1.4, lean("L", 10), S), (1.6, lean("R", 10), S), (1.8, lean("L", 10), S),
                      (2.0, lean("R", 10), S), (2.2, lean("L", 10), S), (2.4, lean("R", 10), S),
                      (2.7, HOME, E, 1.5), (4.6, crouch(ALL, 8), E)), 6.0, "body"),
        KeyTrack(keys((0.0, HOME, E, 1.0), (1.4, head(0, 25), S), (1.6, head(0, -25), S), (1.8, head(0, 25), S),
                      (2.0, head(0, -25), S), (2.2, head(0, 25), S), (2.4, head(0, -25), S),
                      (2.7, HOME, E, 1.5), (4.6, head(-10), E)), 6.0, "head"))
  dance("look_around", "mixed", "Slow look left, pause, sudden look right, glance up and down, back to centre.",
        KeyTrack(keys((0.0, HOME, S), (1.5, lean("L", 5), S), (3.0, lean("R", 5), S)), 6.0, "body"),
        KeyTrack(keys((0.0, HOME, S), (1.2, head(5, 55), E, 0.6), (2.45, head(5, -50), A, 0.5),
                      (3.3, head(20, -30), E, 0.3), (4.2, head(-25, -30), E, 0.2), (5.2, HOME, E)), 6.0, "head"))
  dance("stretch", "aperiodic", "Long front stretch (deep bow), a rear stretch with the hips pushed back, a head shake.",
        KeyTrack(keys((0.0, HOME, E, 0.3), (1.5, bow(40), E, 1.5), (4.0, HOME, E, 0.3),
                      (5.3, c(rock(-12), crouch(REAR, -10), crouch(FRONT, 8)), E, 1.5), (7.8, HOME, E)), 9.6, "body"),
        KeyTrack(keys((0.0, HOME, E), (5.3, head(20), E, 1.5), (7.8, HOME, S), (8.2, head(0, 25), S),
                      (8.5, head(0, -25), S), (8.8, HOME, E)), 9.6, "head"))

  # ---------------------------------------------------------------------------------------------------- aperiodic
  dance("greeting", "aperiodic", "Rises tall, nose up, a small bow, offers the front-right paw with a head tilt.",
        KeyTrack(keys((0.0, HOME, E, 0.4), (1.2, crouch(ALL, -14), E, 0.6), (2.8, bow(24), E, 0.6), (4.2, HOME, E),
                      (5.2, raise_paw("FR", 65), E, 1.2), (7.4, HOME, E, 0.5), (8.7, crouch(ALL, 6), E)),
                 10.0, "body"),
        KeyTrack(keys((0.0, HOME, E), (1.2, head(18), E, 0.6), (2.8, head(-16), E), (5.2, head(10, -20), E, 1.2),
                      (7.4, HOME, E)), 10.0, "head"))
  dance("surprise", "aperiodic", "Idles, startles back with a snap (crouch back, head up), freezes, slowly recovers.",
        KeyTrack(keys((0.0, HOME, S), (1.0, crouch(ALL, 4), S), (2.0, HOME, E),
                      (2.6, c(rock(-12), crouch(REAR, 20), crouch(FRONT, -8)), A, 1.5),
                      (5.5, c(rock(-4), crouch(REAR, 6)), E, 0.8), (8.0, HOME, E)), 9.0, "body"),
        KeyTrack(keys((0.0, HOME, S), (1.0, head(-6, 10), S), (2.0, HOME, E), (2.6, head(25, 0), A, 1.5),
                      (4.8, head(10, 30), E, 0.4), (6.0, head(10, -30), E, 0.4), (7.5, HOME, E)), 9.0, "head"))
  dance("sneak_and_pounce", "aperiodic", "Creeps low and forward with the head down, holds, pounces, wiggles.",
        KeyTrack(keys((0.0, HOME, E), (2.0, c(crouch(ALL, 24), rock(6)), E, 0.6), (3.6, c(crouch(ALL, 30), rock(10)), E, 1.0),
                      (5.0, c(crouch(REAR, 10), rock(-6)), A, 0.3), (6.0, {"RL_hip_roll": 12, "RR_hip_roll": -6}, S),
                      (6.35, {"RL_hip_roll": -6, "RR_hip_roll": 12}, S), (6.7, {"RL_hip_roll": 12, "RR_hip_roll": -6}, S),
                      (7.1, HOME, E, 0.8)), 9.0, "body"),
        KeyTrack(keys((0.0, HOME, E), (2.0, head(-18, 0), E, 0.6), (3.6, head(-10, 10), E, 0.9), (5.0, head(15), A, 0.3),
                      (7.1, HOME, E)), 9.0, "head"))
  dance("beg", "aperiodic", "Sinks the rear, raises one forepaw then the other, head tilted up asking, then stands.",
        KeyTrack(keys((0.0, HOME, E), (1.2, crouch(REAR, 30), E, 0.6), (2.6, c(crouch(REAR, 30), raise_paw("FL", 40, 12)), E, 0.8),
                      (4.2, crouch(REAR, 30), E), (5.2, c(crouch(REAR, 30), raise_paw("FR", 40, 12)), E, 0.8),
                      (6.8, crouch(REAR, 30), E, 0.8), (8.6, HOME, E)), 9.6, "body"),
        KeyTrack(keys((0.0, HOME, E), (1.2, head(22, 0), E), (2.6, head(18, 20), E, 0.8), (4.2, head(22, 0), E),
                      (5.2, head(18, -20), E, 0.8), (6.8, head(25, 0), E, 0.8), (8.6, HOME, E)), 9.6, "head"))
  dance("victory", "aperiodic", "A high rear-left kick with a chin-up accent, triumphant nods, a sway, a right kick.",
        KeyTrack(keys((0.0, HOME, E, 0.3), (0.8, unload("RL", 8), E), (1.5, kick("RL", 60, 8), A, 0.8), (3.0, HOME, E),
                      (5.0, HOME, S), (5.8, lean("L", 12), E, 0.3), (6.8, lean("R", 12), E, 0.3), (7.8, unload("RR", 8), E),
                      (8.4, kick("RR", 50, 8), A, 0.4), (9.4, HOME, E)), 10.5, "body"),
        KeyTrack(keys((0.0, HOME, E), (1.0, HOME, E), (1.5, head(22), A, 0.8), (3.0, HOME, S), *_nods(3.3, 3, 0.6, -14, 8),
                      (5.0, HOME, S), (5.8, head(0, -20), E, 0.3), (6.8, head(0, 20), E, 0.3), (7.9, HOME, E), (8.4, head(15), A, 0.4),
                      (9.4, HOME, E)), 10.5, "head"))
  dance("sleepy", "aperiodic", "Head droops slowly, the body sags and sways, it nods off, then wakes with a jolt.",
        KeyTrack(keys((0.0, HOME, E), (2.5, crouch(ALL, 18), E), (3.5, c(crouch(ALL, 18), lean("L", 6)), S),
                      (4.5, c(crouch(ALL, 18), lean("R", 6)), S), (5.5, crouch(ALL, 22), E, 0.6),
                      (6.6, crouch(ALL, -6), A, 0.6), (8.5, HOME, E)), 10.0, "body"),
        KeyTrack(keys((0.0, HOME, E), (2.5, head(-24), E), (4.5, head(-28, 5), S), (5.5, head(-32, 0), E, 0.5),
                      (6.6, head(10, 0), E, 0.3), (7.2, head(15, 25), S), (7.6, head(15, -25), S), (8.5, HOME, E)),
                 10.0, "head"))
  dance("kick_combo", "aperiodic", "Quick left-right rear kicks, a pause, one high held kick, and a closing bow.",
        KeyTrack(keys((0.0, HOME, E), (0.5, unload("RL", 8), E), (1.1, kick("RL", 45, 8), A), (1.7, unload("RR", 8), E),
                      (2.3, kick("RR", 45, 8), A), (2.9, HOME, E, 0.8), (4.2, unload("RL", 8), E),
                      (4.9, kick("RL", 75, 8), E, 0.8), (6.4, HOME, E), (7.4, bow(26), E, 0.6)), 9.0, "body"),
        KeyTrack(keys((0.0, HOME, E), (0.6, HOME, E), (1.1, head(8, 15), A), (2.3, head(8, -15), A), (2.9, HOME, E, 0.8),
                      (4.9, head(18, 20), E, 0.8), (6.4, HOME, E), (7.4, head(-12), E, 0.6)), 9.0, "head"))
  up_l, down_l = c(raise_paw("FL", 25), FL_knee=25), c(lift("FL", 20), FL_hip_pitch=-5)
  up_r, down_r = c(raise_paw("FR", 25), FR_knee=25), c(lift("FR", 20), FR_hip_pitch=-5)
  dance("dig", "aperiodic", "Digs with the front-left paw three strokes, looks down at the hole, digs with the right.",
        KeyTrack(keys((0.0, HOME, E), (0.6, unload("FL"), E), (1.0, up_l, S), (1.35, down_l, S), (1.7, up_l, S),
                      (2.05, down_l, S), (2.4, up_l, S), (2.75, down_l, E), (3.2, HOME, E, 1.3), (5.1, unload("FR"), E),
                      (5.5, up_r, S), (5.85, down_r, S), (6.2, up_r, S), (6.55, down_r, E), (7.0, HOME, E)),
                 9.0, "body"),
        KeyTrack(keys((0.0, HOME, E), (1.0, head(-25), E), (3.2, head(-40, 10), E, 1.0), (5.5, head(-25), E),
                      (7.0, HOME, E)), 9.0, "head"))
  dance("proud_pose", "aperiodic", "Stands tall, chin high, slowly scans the room, holds a pointer pose, relaxes.",
        KeyTrack(keys((0.0, HOME, E), (1.5, crouch(ALL, -16), E, 3.0), (5.5, c(crouch(ALL, -10), raise_paw("FL", 40)), E, 1.5),
                      (8.0, HOME, E)), 9.6, "body"),
        KeyTrack(keys((0.0, HOME, E), (1.5, head(20), E), (3.0, head(20, 40), E, 0.4), (4.6, head(20, -40), E),
                      (5.5, head(12, 0), E, 1.5), (8.0, HOME, E)), 9.6, "head"))
  dance("curious_tilt", "aperiodic", "Puzzled head tilts with pauses, a step-back lean, then a peek forward.",
        KeyTrack(keys((0.0, HOME, E, 1.4), (3.0, rock(-8), E, 1.2), (5.6, rock(10), E, 1.2), (7.8, HOME, E)), 9.0, "body"),
        KeyTrack(keys((0.0, HOME, E), (0.8, head(10, 30), E, 0.6), (2.0, head(14, -30), A, 0.8), (3.4, head(-5, 0), E, 0.6),
                      (4.6, head(10, 20), S), (5.6, head(-18, 0), E, 1.2), (7.8, HOME, E)), 9.0, "head"))
  dance("finale", "aperiodic", "Two big bounces, a left paw wave, a bow and a tall final pose held.",
        KeyTrack(keys((0.0, HOME, E), (0.4, crouch(ALL, 18), E), (0.8, HOME, E), (1.2, crouch(ALL, 18), E),
                      (1.6, HOME, E), (2.4, raise_paw("FL", 60), E), (2.8, c(raise_paw("FL", 60), FL_knee=20), S),
                      (3.2, raise_paw("FL", 60), S), (3.6, c(raise_paw("FL", 60), FL_knee=20), E), (4.4, HOME, E),
                      (5.6, bow(32), E, 1.0), (7.6, crouch(ALL, -14), E, 2.2), (11.0, HOME, E)), 12.0, "body"),
        KeyTrack(keys((0.0, head(-6), S), (0.4, head(8), S), (0.8, head(-6), S), (1.2, head(8), S), (1.6, HOME, E),
                      (2.4, head(12, 20), E), (4.4, HOME, E), (5.6, head(-18), E, 1.0), (7.6, head(22, -10), A, 2.2),
                      (11.0, HOME, E)), 12.0, "head"))
  return out


@functools.lru_cache(maxsize=None)
def dances() -> dict[str, Dance]:
  """All 34 dances by name (built once)."""
  built = _dances()
  return {d.name: d for d in built}


def dance_names() -> tuple[str, ...]:
  return tuple(dances())


def get(name: str) -> Dance:
  table = dances()
  if name not in table:
    raise KeyError(f"unknown dance {name!r}; known: {', '.join(table)}")
  return table[name]


def describe() -> list[tuple[str, str, float, str]]:
  """(name, periodicity tag, cycle s, description) of every dance, for `python -m dfm_jax.motion list`."""
  return [(n, get(n).tag, get(n).cycle_s, get(n).description) for n in dance_names()]


def periodicity(name: str) -> str:
  """'periodic', 'mixed' (periodic phrases with pauses, accents or tempo changes) or 'aperiodic'."""
  return get(name).tag


def is_periodic(name: str) -> bool:
  return periodicity(name) == "periodic"


@functools.lru_cache(maxsize=1024)
def build_clip(name: str, speed: float = 1.0, duration_s: float = 6.0, fps: float = robot.MOTION_FPS) -> MotionClip:
  """The dance played `speed` times faster (any positive speed), sampled at fps for duration_s seconds."""
  return get(name).to_clip(speed=speed, duration_s=duration_s, fps=fps)


def clip_label(clip) -> str:
  """'name@speed', how run configs and policy metadata name a library clip (e.g. 'head_bob@1.25')."""
  return f"{clip.name}@{clip.speed:g}"


def clips_from_labels(labels) -> list[MotionClip]:
  """The library clips that `clip_label` named, in order."""
  clips = []
  for label in labels:
    name, at, speed = str(label).rpartition("@")
    if not at:
      raise ValueError(f"clip label {label!r}: expected 'name@speed', e.g. 'head_bob@1'")
    clips.append(build_clip(name, float(speed)))
  return clips


def all_clips(speeds=SPEEDS, duration_s: float = 6.0, fps: float = robot.MOTION_FPS) -> list[MotionClip]:
  """Every dance at every speed, dance-major (34 x 5 = 170 clips by default). Clips are immutable and cached."""
  return [build_clip(name, float(s), duration_s, fps) for name in dance_names() for s in speeds]
