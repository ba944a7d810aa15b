"""Meta-World's Sawyer tasks stepped in one batch: every slot's physics on threads, then the
observations, rewards and successes of all slots in array operations.

Meta-World's ``step`` spends 70-90% of its time in Python around the physics (a list
comprehension over every contact, scipy's quaternion of one matrix, the reward's scalar
numpy). Here each slot keeps the Meta-World environment it would have stepped (its own
``MjModel`` and ``MjData``), and a step does, per slot, exactly the MuJoCo calls Meta-World's
step makes, in the same order:

    mocap_pos <- clip(mocap_pos + clip(a[:3]) / 100, mocap_low, mocap_high); mocap_quat <- (1, 0, 1, 0)
    ctrl <- (a[3], -a[3]); mj_step(model, data, frame_skip); mj_forward(model, data)

(gymnasium's ``mj_rnePostConstraint`` after the step only fills ``cacc`` and the ``cfrc``
forces, which neither the observation nor these tasks' rewards read; it is skipped.) The same
state follows bit for bit. The observation (hand, gripper opening, object position and
quaternion, the previous frame; clipped to Meta-World's observation space), the v2 reward and
``success`` are then computed over all slots at once, term for term as the task's
``evaluate_state`` does. The ``info`` keys that only Meta-World's own logging reads
(``grasp_success``, which walks the contacts, ``near_object`` and the like) are not computed.

Resets are Meta-World's own ``reset_model`` with the start jitter of :meth:`SawyerTaskEnv.reset`,
called once where Meta-World's ``reset`` calls it twice (:func:`reset_once`), so a slot's episode
is the one :class:`~mtirl_tasks.sawyer.SawyerTaskEnv` gives for the same seed.
:func:`mtirl_tasks.sawyer.compare_with_metaworld` compares the two step for step
(tests/unit/test_sawyer_batch.py, benchmarks/sawyer_batch_check.py).

Kernels exist for the ten MT10 environments (reach, push, pick-place, door-open, drawer-open,
drawer-close, button-press-topdown, peg-insert-side, window-open, window-close), which cover
mw-reach2, mw-push2 and mw-mt10; :func:`batched` says whether a suite's tasks all have one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from mtirl_tasks._mujoco_batch import MujocoVectorEnv, SlotThreads, default_threads
from scipy.spatial.transform import Rotation

_MOCAP_QUAT = np.array([1.0, 0.0, 1.0, 0.0])


def _norm(d: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis, summed in index order (as ``np.linalg.norm`` of a
    short vector; the tests check the two agree)."""
    total = d[..., 0] * d[..., 0]
    for k in range(1, d.shape[-1]):
        total = total + d[..., k] * d[..., k]
    return np.sqrt(total)


def tolerance(x: np.ndarray, lower: float, upper: float, margin: Any,
              sigmoid: str = "long_tail", value_at_margin: float = 0.1) -> np.ndarray:
    """Meta-World's ``reward_utils.tolerance`` over arrays (the margin per slot): 1 inside
    [lower, upper], else sigmoid(d) of the distance d to the nearest bound over the margin
    (``long_tail``: 1 / ((d s)^2 + 1), s = sqrt(1 / value_at_margin - 1); ``gaussian``:
    exp(-(d s)^2 / 2), s = sqrt(-2 log value_at_margin)); 0 outside where the margin is 0."""
    x = np.asarray(x, dtype=np.float64)
    margin = np.asarray(margin, dtype=np.float64)  # broadcast against x by each operation
    in_bounds = (lower <= x) & (x <= upper)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        d = np.where(x < lower, lower - x, x - upper) / margin
        # Meta-World squares a numpy scalar, ``** 2``, which calls C's pow(); on an array numpy
        # squares by multiplication instead, which differs from pow() in the last bit now and
        # then. An exponent array keeps numpy on pow().
        two = np.full(d.shape, 2.0)
        if sigmoid == "long_tail":
            scale = np.sqrt(1 / value_at_margin - 1)
            tail = 1 / (np.power(d * scale, two) + 1)
        elif sigmoid == "gaussian":
            scale = np.sqrt(-2 * np.log(value_at_margin))
            tail = np.exp(-0.5 * np.power(d * scale, two))
        else:
            raise ValueError(f"no {sigmoid} sigmoid here")
    return np.where(in_bounds, 1.0, np.where(margin == 0, 0.0, tail))


def hamacher(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Meta-World's ``hamacher_product``: a b / (a + b - a b), 0 where that denominator is 0."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    denominator = a + b - (a * b)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(denominator > 0, (a * b) / np.where(denominator > 0, denominator, 1.0), 0.0)


def _rect_prism(curr: np.ndarray, zero: np.ndarray, one: np.ndarray) -> np.ndarray:
    """Meta-World's ``rect_prism_tolerance`` over rows: the product of curr's scaled offsets
    from `zero` towards `one` inside the box they span, 1 outside it."""
    lo, hi = np.minimum(zero, one), np.maximum(zero, one)
    inside = np.all((lo <= curr) & (curr <= hi), axis=-1)
    diff = one - zero
    with np.errstate(divide="ignore", invalid="ignore"):
        scaled = (curr - zero) / diff
        value = scaled[:, 0] * scaled[:, 1] * scaled[:, 2]
    return np.where(inside, value, 1.0)


class Frame:
    """What a step leaves for a task's reward, over that task's slots: Meta-World's clipped
    observation ``raw`` [k, 39], the clipped actions [k, 4], the positions [k, 3] of the hand
    (``hand``), the tool centre (``tcp``), the gripper pads (``left_pad``, ``right_pad``), the
    task's extra sites (``sites`` [k, s, 3]) and joints (``joints`` [k, j]), and the constants
    Meta-World set at the slots' last reset (``c``: attribute name -> [k, ...])."""

    def __init__(self, **fields: Any) -> None:
        self.__dict__.update(fields)

    @property
    def obj(self) -> np.ndarray:
        return self.raw[:, 4:7]


def _reach(f: Frame) -> tuple[np.ndarray, np.ndarray]:
    """reach-v3 (``SawyerReachEnvV3.compute_reward``, v2): 10 tolerance(|tcp - target|,
    (0, 0.05), |hand_init - target|); success |tcp - target| <= 0.05."""
    c = f.c
    tcp_to_target = _norm(f.tcp - c["_target_pos"])
    in_place = tolerance(tcp_to_target, 0.0, 0.05, _norm(c["hand_init_pos"] - c["_target_pos"]))
    return 10 * in_place, tcp_to_target <= 0.05


def _caging(f: Frame, obj: np.ndarray, *, obj_radius: float, pad_success_thresh: float,
            xz_thresh: float, desired_gripper_effort: float = 1.0) -> np.ndarray:
    """``SawyerXYZEnv._gripper_caging_reward``, its high-density variant (push, peg insert)."""
    c = f.c
    pad_y = np.stack([f.left_pad[:, 1], f.right_pad[:, 1]], -1)
    pad_to_obj = np.abs(pad_y - obj[:, 1:2])
    pad_to_objinit = np.abs(pad_y - c["obj_init_pos"][:, 1:2])
    margin = np.abs(pad_to_objinit - pad_success_thresh)
    lr = [tolerance(pad_to_obj[:, i], obj_radius, pad_success_thresh, margin[:, i])
          for i in range(2)]
    caging_y = hamacher(lr[0], lr[1])
    xz = [0, 2]
    xz_margin = _norm(c["obj_init_pos"][:, xz] - c["init_tcp"][:, xz]) - xz_thresh
    caging_xz = tolerance(_norm(f.tcp[:, xz] - obj[:, xz]), 0.0, xz_thresh, xz_margin)
    effort = f.action[:, -1]
    gripper_closed = np.minimum(np.maximum(0, effort), desired_gripper_effort) / desired_gripper_effort
    caging = hamacher(caging_y, caging_xz)
    gripping = np.where(caging > 0.97, gripper_closed, 0.0)
    return (hamacher(caging, gripping) + caging) / 2


def _push(f: Frame) -> tuple[np.ndarray, np.ndarray]:
    """push-v3 (``SawyerPushEnvV3.compute_reward``, v2): 2 x caging; plus 1 + that + 5 x
    in_place once the tool centre is within 0.02 of the puck with the gripper open; 10 within
    the 0.05 target radius, which is also success."""
    c, obj, tcp_opened = f.c, f.obj, f.raw[:, 3]
    tcp_to_obj = _norm(obj - f.tcp)
    target_to_obj = _norm(obj - c["_target_pos"])
    target_to_obj_init = _norm(c["obj_init_pos"] - c["_target_pos"])
    in_place = tolerance(target_to_obj, 0.0, 0.05, target_to_obj_init)
    grasped = _caging(f, obj, obj_radius=0.015, pad_success_thresh=0.05, xz_thresh=0.005)
    reward = 2 * grasped
    reward = np.where((tcp_to_obj < 0.02) & (tcp_opened > 0),
                      reward + (1.0 + reward + 5.0 * in_place), reward)
    reward = np.where(target_to_obj < 0.05, 10.0, reward)
    return reward, target_to_obj <= 0.05


def _pick_place(f: Frame) -> tuple[np.ndarray, np.ndarray]:
    """pick-place-v3 (``SawyerPickPlaceEnvV3.compute_reward`` and its own caging reward, v2);
    success |obj - target| <= 0.07."""
    c, obj, tcp, tcp_opened = f.c, f.obj, f.tcp, f.raw[:, 3]
    target = c["_target_pos"]
    obj_to_target = _norm(obj - target)
    tcp_to_obj = _norm(obj - tcp)
    in_place = tolerance(obj_to_target, 0.0, 0.05, _norm(c["obj_init_pos"] - target))
    # its _gripper_caging_reward
    pad_success_margin, x_z_success_margin, obj_radius = 0.05, 0.005, 0.015
    delta_left = f.left_pad[:, 1] - obj[:, 1]
    delta_right = obj[:, 1] - f.right_pad[:, 1]
    # Meta-World's init_left_pad and init_right_pad are views of the pads' live positions
    # (get_body_com returns data.xpos rows), so its margins use where the pads are now
    right_margin = np.abs(np.abs(obj[:, 1] - f.right_pad[:, 1]) - pad_success_margin)
    left_margin = np.abs(np.abs(obj[:, 1] - f.left_pad[:, 1]) - pad_success_margin)
    right_caging = tolerance(delta_right, obj_radius, pad_success_margin, right_margin)
    left_caging = tolerance(delta_left, obj_radius, pad_success_margin, left_margin)
    y_caging = hamacher(left_caging, right_caging)

    def xz(v: np.ndarray) -> np.ndarray:
        return v + np.stack([np.zeros(len(v)), -v[:, 1], np.zeros(len(v))], -1)

    tcp_obj_norm_x_z = _norm(xz(tcp) - xz(obj))
    x_z_margin = _norm(xz(c["obj_init_pos"]) - xz(c["init_tcp"])) - x_z_success_margin
    x_z_caging = tolerance(tcp_obj_norm_x_z, 0.0, x_z_success_margin, x_z_margin)
    gripper_closed = np.minimum(np.maximum(0, f.action[:, -1]), 1)
    caging = hamacher(y_caging, x_z_caging)
    gripping = np.where(caging > 0.97, gripper_closed, 0.0)
    grasped = (hamacher(caging, gripping) + caging) / 2
    reward = hamacher(grasped, in_place)
    lifted = (tcp_to_obj < 0.02) & (tcp_opened > 0) & (obj[:, 2] - 0.01 > c["obj_init_pos"][:, 2])
    reward = np.where(lifted, reward + (1.0 + 5.0 * in_place), reward)
    reward = np.where(obj_to_target < 0.05, 10.0, reward)
    return reward, obj_to_target <= 0.07


def _door_open(f: Frame) -> tuple[np.ndarray, np.ndarray]:
    """door-open-v3 (``SawyerDoorEnvV3.compute_reward``, v2): 2 hamacher(ready to open, grab
    effort) + 8 opened, 10 once the handle's x is within 0.08 of the target's (success)."""
    raw, target = f.raw, f.c["_target_pos"]
    theta = f.joints[:, 0]
    grab = (np.clip(f.action[:, 3], -1, 1) + 1.0) / 2.0
    hand = raw[:, :3]
    door = raw[:, 4:7] + np.array([-0.05, 0, 0])
    threshold = 0.12
    radius = _norm(hand[:, :2] - door[:, :2])
    with np.errstate(divide="ignore", invalid="ignore"):
        floor = np.where(radius <= threshold, 0.0,
                         0.04 * np.log(np.where(radius > threshold, radius - threshold, 1.0)) + 0.4)
    above_floor = np.where(hand[:, 2] >= floor, 1.0,
                           tolerance(floor - hand[:, 2], 0.0, 0.01, floor / 2.0))
    in_place = tolerance(_norm(hand - door - np.array([0.05, 0.03, -0.01])), 0, threshold / 2.0,
                         0.5)
    ready = hamacher(above_floor, in_place)
    door_angle = -theta
    opened = 0.2 * (theta < -np.pi / 90.0).astype(np.float64) + 0.8 * tolerance(
        np.pi / 2.0 + np.pi / 6 - door_angle, 0, 0.5, np.pi / 3.0)
    reward = 2.0 * hamacher(ready, grab) + 8.0 * opened
    success = np.abs(raw[:, 4] - target[:, 0]) <= 0.08
    return np.where(success, 10.0, reward), success


def _drawer_open(f: Frame) -> tuple[np.ndarray, np.ndarray]:
    """drawer-open-v3 (``SawyerDrawerOpenEnvV3.compute_reward``, v2): 5 (caging + opening);
    success |handle - target| <= 0.03."""
    c, raw = f.c, f.raw
    gripper, handle, target, max_dist = raw[:, :3], raw[:, 4:7], c["_target_pos"], c["maxDist"]
    handle_error = _norm(handle - target)
    opening = tolerance(handle_error, 0, 0.02, max_dist)
    handle_pos_init = target + np.stack([np.zeros_like(max_dist), max_dist,
                                         np.zeros_like(max_dist)], -1)
    scale = np.array([3.0, 3.0, 1.0])
    gripper_error = (handle - gripper) * scale
    gripper_error_init = (handle_pos_init - c["init_tcp"]) * scale
    caging = tolerance(_norm(gripper_error), 0, 0.01, _norm(gripper_error_init))
    reward = (caging + opening) * 5.0
    return reward, handle_error <= 0.03


def _drawer_close(f: Frame) -> tuple[np.ndarray, np.ndarray]:
    """drawer-close-v3 (``SawyerDrawerCloseEnvV3.compute_reward``, v2): 10 hamacher(reach x
    grip, in place), 10 within TARGET_RADIUS + 0.015 (success)."""
    c, obj, tcp = f.c, f.obj, f.tcp
    target, radius = c["_target_pos"], c["TARGET_RADIUS"]
    target_to_obj = _norm(obj - target)
    target_to_obj_init = _norm(c["obj_init_pos"] - target)
    in_place = tolerance(target_to_obj, 0, radius, np.abs(target_to_obj_init - radius))
    handle_reach_radius = 0.005
    tcp_to_obj = _norm(obj - tcp)
    tcp_to_obj_init = _norm(c["obj_init_pos"] - c["init_tcp"])
    reach = tolerance(tcp_to_obj, 0, handle_reach_radius,
                      np.abs(tcp_to_obj_init - handle_reach_radius), sigmoid="gaussian")
    gripper_closed = np.minimum(np.maximum(0, f.action[:, -1]), 1)
    reach = hamacher(reach, gripper_closed)
    success = target_to_obj <= radius + 0.015
    reward = np.where(success, 1.0, hamacher(reach, in_place)) * 10
    return reward, success


def _button_press_topdown(f: Frame) -> tuple[np.ndarray, np.ndarray]:
    """button-press-topdown-v3 (``SawyerButtonPressTopdownEnvV3.compute_reward``, v2):
    5 hamacher(1 - gripper opening, near button), plus 5 x pressed within 0.03 of it; success
    when the button is within 0.024 of the hole's height."""
    c, raw, obj, tcp = f.c, f.raw, f.obj, f.tcp
    tcp_to_obj = _norm(obj - tcp)
    tcp_to_obj_init = _norm(obj - c["init_tcp"])
    obj_to_target = np.abs(c["_target_pos"][:, 2] - obj[:, 2])
    tcp_closed = 1 - raw[:, 3]
    near_button = tolerance(tcp_to_obj, 0, 0.01, tcp_to_obj_init)
    pressed = tolerance(obj_to_target, 0, 0.005, c["_obj_to_target_init"])
    reward = 5 * hamacher(tcp_closed, near_button)
    reward = np.where(tcp_to_obj <= 0.03, reward + 5 * pressed, reward)
    return reward, obj_to_target <= 0.024


def _peg_insert_side(f: Frame) -> tuple[np.ndarray, np.ndarray]:
    """peg-insert-side-v3 (``SawyerPegInsertionSideEnvV3.compute_reward``, v2); success when
    the peg's head is within 0.07 of the target (scaled 1, 2, 2)."""
    c, obj, tcp, tcp_opened = f.c, f.obj, f.tcp, f.raw[:, 3]
    head, brc1, tlc1, brc2, tlc2 = (f.sites[:, k] for k in range(5))
    target = c["_target_pos"]
    tcp_to_obj = _norm(obj - tcp)
    scale = np.array([1.0, 2.0, 2.0])
    obj_to_target = _norm((head - target) * scale)
    in_place_margin = _norm((c["peg_head_pos_init"] - target) * scale)
    in_place = tolerance(obj_to_target, 0, c["TARGET_RADIUS"], in_place_margin)
    boxes = hamacher(_rect_prism(head, brc2, tlc2), _rect_prism(head, brc1, tlc1))
    in_place = hamacher(in_place, boxes)
    grasped = _caging(f, obj, obj_radius=0.0075, pad_success_thresh=0.03, xz_thresh=0.005)
    lifted = (tcp_to_obj < 0.08) & (tcp_opened > 0) & (obj[:, 2] - 0.01 > c["obj_init_pos"][:, 2])
    grasped = np.where(lifted, 1.0, grasped)
    reward = hamacher(grasped, in_place)
    reward = np.where(lifted, reward + (1.0 + 5 * in_place), reward)
    reward = np.where(obj_to_target <= 0.07, 10.0, reward)
    return reward, obj_to_target <= 0.07


def _window(sigmoid: str, init_key: str) -> Callable[[Frame], tuple[np.ndarray, np.ndarray]]:
    def reward(f: Frame) -> tuple[np.ndarray, np.ndarray]:
        c, obj, tcp = f.c, f.obj, f.tcp
        target, radius = c["_target_pos"], c["TARGET_RADIUS"]
        target_to_obj = np.abs(obj[:, 0] - target[:, 0])
        target_to_obj_init = np.abs(c[init_key][:, 0] - target[:, 0])
        in_place = tolerance(target_to_obj, 0, radius, np.abs(target_to_obj_init - radius))
        handle_radius = 0.02
        tcp_to_obj = _norm(obj - tcp)
        tcp_to_obj_init = _norm(c["window_handle_pos_init"] - c["init_tcp"])
        reach = tolerance(tcp_to_obj, 0, handle_radius, np.abs(tcp_to_obj_init - handle_radius),
                          sigmoid=sigmoid)
        return 10 * hamacher(reach, in_place), target_to_obj <= radius

    reward.__doc__ = (f"window-{'open' if init_key == 'obj_init_pos' else 'close'}-v3 (v2): 10 "
                      "hamacher(reach the handle, the handle's x at the target's); success "
                      "within TARGET_RADIUS in x.")
    return reward


@dataclass(frozen=True)
class Kernel:
    """How to observe and reward one Meta-World environment over slots.

    Attributes:
        reward: Frame -> (reward, success) over the environment's slots.
        position: where ``_get_pos_objects`` reads the object: (``body``, ``geom`` or ``site``,
            name, offset added).
        orientation: where ``_get_quat_objects`` reads it: (``geom_mat``/``site_mat``, name) for
            scipy's quaternion of that frame, (``body_quat``, name) for MuJoCo's own, or None
            (zeros).
        sites: further sites the reward reads (``Frame.sites``), joints (``Frame.joints``).
        consts: attributes of the environment fixed at reset that the reward reads.
    """

    reward: Callable[[Frame], tuple[np.ndarray, np.ndarray]]
    position: tuple[str, str, tuple[float, float, float]]
    orientation: tuple[str, str] | None
    consts: tuple[str, ...]
    sites: tuple[str, ...] = ()
    joints: tuple[str, ...] = ()


_NO_OFFSET = (0.0, 0.0, 0.0)
_PEG_SITES = ("pegHead", "bottom_right_corner_collision_box_1", "top_left_corner_collision_box_1",
              "bottom_right_corner_collision_box_2", "top_left_corner_collision_box_2")
KERNELS: dict[str, Kernel] = {
    "reach-v3": Kernel(_reach, ("body", "obj", _NO_OFFSET), ("geom_mat", "objGeom"),
                       ("_target_pos", "hand_init_pos")),
    "push-v3": Kernel(_push, ("body", "obj", _NO_OFFSET), ("geom_mat", "objGeom"),
                      ("_target_pos", "obj_init_pos", "init_tcp")),
    "pick-place-v3": Kernel(_pick_place, ("body", "obj", _NO_OFFSET), ("geom_mat", "objGeom"),
                            ("_target_pos", "obj_init_pos", "init_tcp")),
    "door-open-v3": Kernel(_door_open, ("geom", "handle", _NO_OFFSET), ("geom_mat", "handle"),
                           ("_target_pos",), joints=("doorjoint",)),
    "drawer-open-v3": Kernel(_drawer_open, ("body", "drawer_link", (0.0, -0.16, 0.0)),
                             ("body_quat", "drawer_link"), ("_target_pos", "maxDist", "init_tcp")),
    "drawer-close-v3": Kernel(_drawer_close, ("body", "drawer_link", (0.0, -0.16, 0.05)), None,
                              ("_target_pos", "obj_init_pos", "init_tcp", "TARGET_RADIUS")),
    "button-press-topdown-v3": Kernel(
        _button_press_topdown, ("body", "button", (0.0, 0.0, 0.193)), ("body_quat", "button"),
        ("_target_pos", "init_tcp", "_obj_to_target_init")),
    "peg-insert-side-v3": Kernel(
        _peg_insert_side, ("site", "pegGrasp", _NO_OFFSET), ("site_mat", "pegGrasp"),
        ("_target_pos", "obj_init_pos", "init_tcp", "peg_head_pos_init", "TARGET_RADIUS"),
        sites=_PEG_SITES),
    "window-open-v3": Kernel(_window("long_tail", "obj_init_pos"),
                             ("site", "handleOpenStart", _NO_OFFSET), None,
                             ("_target_pos", "obj_init_pos", "init_tcp", "window_handle_pos_init",
                              "TARGET_RADIUS")),
    "window-close-v3": Kernel(_window("gaussian", "window_handle_pos_init"),
                              ("site", "handleCloseStart", _NO_OFFSET), None,
                              ("_target_pos", "init_tcp", "window_handle_pos_init",
                               "TARGET_RADIUS")),
}
"""Meta-World environment name -> how to observe and reward it over slots."""


def _rows(index: np.ndarray) -> slice | np.ndarray:
    """`index` (ascending slot numbers) as a slice where it is one contiguous run."""
    if index.size and index[-1] - index[0] + 1 == index.size:
        return slice(int(index[0]), int(index[-1]) + 1)
    return index


def batched(tasks: Any) -> bool:
    """Whether every task (:class:`~mtirl_tasks.sawyer.SawyerTask`) has a kernel here."""
    return all(t.env_name in KERNELS for t in tasks)


def reset_once(slot: Any, seed: int | None) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`SawyerTaskEnv.reset <mtirl_tasks.sawyer.SawyerTaskEnv.reset>` of `slot` with the
    environment's model reset once instead of twice: Meta-World's ``reset`` calls its
    ``reset_model`` (50 hand-settling steps of 5 physics steps), then gymnasium's, which clears
    the simulation (``mj_resetData``) and calls ``reset_model`` again, so the first call's
    physics is discarded. With the configuration frozen the first call leaves nothing the second
    reads (tests/unit/test_sawyer_batch.py checks the episodes against the full reset). Returns
    the observation and the task's point.

    A slot's first reset is Meta-World's full one: some environments move a body of the model
    in ``reset_model`` and read a position from it before the next forward pass (window-open and
    window-close read their handle's site after moving the window), so what they read is where
    the previous ``reset_model`` put the body. Within Meta-World's reset that is the first call,
    with this episode's configuration; here it is the previous episode's, the same wherever such
    a body has no start jitter (the windows have none). The first reset has no previous one."""
    import gymnasium as gym
    import mujoco

    if not getattr(slot, "_reset_before", False):
        slot._reset_before = True
        obs, info = slot.reset(seed=seed)
        return obs, info["position"]
    gym.Env.reset(slot, seed=seed)  # seeds the start jitter's stream, as SawyerTaskEnv.reset
    rng, env = slot.np_random, slot.env
    env.hand_init_pos = slot._hand0 + rng.uniform(-1.0, 1.0, 3) * slot._hand_jitter
    env._last_rand_vec = slot._vec0 + rng.uniform(-1.0, 1.0, slot._vec0.size) * slot._vec_jitter
    env.curr_path_length = 0
    mujoco.mj_resetData(env.model, env.data)
    raw = env.reset_model()
    env._prev_obs = raw[:18].copy()
    raw[18:36] = env._prev_obs
    raw = raw.astype(np.float64)
    slot._t, slot._reached = 0, False
    return slot._obs(raw), slot._point(raw)


class SawyerBatchVectorEnv(MujocoVectorEnv):
    """Slots of :class:`~mtirl_tasks.sawyer.SawyerTaskEnv`, stepped as the module docstring says.

    The vector-env contract is :class:`~mtirl.vector.WorkerVectorEnv`'s: ``autoreset_mode``
    DISABLED (a finished slot is not stepped again until the next ``reset``; it repeats its last
    observation and info with reward 0 and both flags False), ``reset(seed=s)`` seeds slot i with
    s + i, ``info`` holds ``success`` and ``position`` as arrays.
    """

    def __init__(self, make_slot: Callable[[int], Any], task_ids: np.ndarray,
                 threads: int = 0) -> None:
        import mujoco

        self.slots = [make_slot(int(t)) for t in np.asarray(task_ids)]
        obs_dim = self.slots[0].observation_space.shape[0]
        super().__init__(task_ids, obs_dim, 4)
        self._mujoco = mujoco
        n = self.num_envs
        names = [s.spec_task.env_name for s in self.slots]
        missing = sorted(set(names) - set(KERNELS))
        if missing:
            raise ValueError(f"no batched stepping for {', '.join(missing)}")
        # each kernel's slots: a slice where they are contiguous (a view, not a copy, per read)
        self._groups = [(KERNELS[name], _rows(np.flatnonzero([x == name for x in names])))
                        for name in sorted(set(names))]
        envs = [s.env for s in self.slots]
        self._scale = self.slots[0]._scale
        self._tcp_point = np.array([s.spec_task.point == "tcp" for s in self.slots])
        self._action_scale = np.array([float(e.action_scale) for e in envs])[:, None]
        self._mocap_low = np.stack([e.mocap_low for e in envs])
        self._mocap_high = np.stack([e.mocap_high for e in envs])
        self._obs_low = np.stack([e.sawyer_observation_space.low for e in envs])
        self._obs_high = np.stack([e.sawyer_observation_space.high for e in envs])
        self._frame_skip = [int(e.frame_skip) for e in envs]
        self._terminate = np.array([s.terminate_on_success for s in self.slots])
        self._horizon = np.array([s.horizon for s in self.slots])
        # what each step reads, per slot: (MjData array, index, row of a buffer here)
        self._common = np.zeros((n, 7, 3))  # hand, claws r/l, pads l/r, end-effector sites r/l
        self._objpos = np.zeros((n, 3))
        self._orient = np.zeros((n, 9))
        self._sites = np.zeros((n, max(len(k.sites) for k, _ in self._groups) or 1, 3))
        self._joints = np.zeros((n, max(len(k.joints) for k, _ in self._groups) or 1))
        self._readers: list[list[tuple[np.ndarray, Any, np.ndarray]]] = []
        mocap_ids = []
        for i, (slot, env) in enumerate(zip(self.slots, envs)):
            kernel = KERNELS[slot.spec_task.env_name]
            m, d = env.model, env.data
            xpos, site_xpos, geom_xpos = d.xpos, d.site_xpos, d.geom_xpos
            # rows of one array read together where they can be (a row each costs more)
            bodies = np.array([m.body(b).id for b in
                               ("hand", "rightclaw", "leftclaw", "leftpad", "rightpad")])
            readers = [(xpos, bodies, self._common[i, 0:5]),
                       (site_xpos, np.array([m.site("rightEndEffector").id,
                                             m.site("leftEndEffector").id]),
                        self._common[i, 5:7])]
            kind, name, _ = kernel.position
            source = {"body": (xpos, m.body), "geom": (geom_xpos, m.geom),
                      "site": (site_xpos, m.site)}[kind]
            readers.append((source[0], source[1](name).id, self._objpos[i]))
            if kernel.orientation is not None:
                kind, name = kernel.orientation
                if kind == "geom_mat":
                    readers.append((d.geom_xmat, m.geom(name).id, self._orient[i]))
                elif kind == "site_mat":
                    readers.append((d.site_xmat, m.site(name).id, self._orient[i]))
                else:
                    readers.append((d.xquat, m.body(name).id, self._orient[i, :4]))
            if kernel.sites:
                readers.append((site_xpos, np.array([m.site(x).id for x in kernel.sites]),
                                self._sites[i, :len(kernel.sites)]))
            for k, x in enumerate(kernel.joints):
                adr = int(m.jnt_qposadr[m.joint(x).id])
                readers.append((d.qpos, slice(adr, adr + 1), self._joints[i, k:k + 1]))
            self._readers.append(readers)
            mocap_ids.append(int(m.body_mocapid[m.body("mocap").id]))
        self._mjdata = [(e.model, e.data) for e in envs]
        # each slot's inputs as numpy views, fetched once (a fresh view per access costs more
        # than the write): (mocap_pos row, mocap_quat row, ctrl)
        self._inputs = [(e.data.mocap_pos[j], e.data.mocap_quat[j], e.data.ctrl)
                        for e, j in zip(envs, mocap_ids)]
        # the object's position offset and orientation, by slot rather than by kernel
        offsets = np.array([KERNELS[name].position[2] for name in names])
        self._offset_rows = np.flatnonzero(np.any(offsets != 0, axis=1))
        self._offsets = offsets[self._offset_rows]
        kinds = [(KERNELS[name].orientation or ("none",))[0] for name in names]
        self._quat_rows = np.flatnonzero([k == "body_quat" for k in kinds])
        self._mat_rows = np.flatnonzero([k in ("geom_mat", "site_mat") for k in kinds])
        self._mocap = np.zeros((n, 3))
        self._prev = np.zeros((n, 18))
        self._obs = np.zeros((n, obs_dim), np.float32)
        self._success = np.zeros(n, dtype=bool)
        self._position = np.zeros((n, 3))
        self._done = np.ones(n, dtype=bool)
        self._t = np.zeros(n, dtype=np.int64)
        self._consts: list[dict[str, np.ndarray]] = []
        self.threads = default_threads() if threads <= 0 else int(threads)
        self._threads = SlotThreads(n, self.threads, "mtirl-mw")

    # -- per slot, on the threads ------------------------------------------------------------
    def _gather(self, i: int) -> None:
        for source, index, row in self._readers[i]:
            row[...] = source[index]

    def _step_chunk(self, lo: int, hi: int, mocap: np.ndarray, grip: list[float],
                    active: list[bool]) -> None:
        mj_step, mj_forward = self._mujoco.mj_step, self._mujoco.mj_forward
        mjdata, inputs, frame_skip = self._mjdata, self._inputs, self._frame_skip
        gather = self._gather
        for i in range(lo, hi):
            if not active[i]:
                continue
            m, d = mjdata[i]
            mocap_pos, mocap_quat, ctrl = inputs[i]
            mocap_pos[:] = mocap[i]
            mocap_quat[:] = _MOCAP_QUAT
            ctrl[0] = grip[i]
            ctrl[1] = -grip[i]
            mj_step(m, d, frame_skip[i])
            mj_forward(m, d)
            gather(i)

    def _reset_chunk(self, lo: int, hi: int, seeds: list[int | None]) -> None:
        for i in range(lo, hi):
            obs, position = reset_once(self.slots[i], seeds[i])
            self._obs[i] = obs
            self._position[i] = position
            self._gather(i)

    # -- the vector env -------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        n = self.num_envs
        seeds: list[int | None] = [None] * n if seed is None else [int(seed) + i for i in range(n)]
        self._threads.run(self._reset_chunk, seeds)
        envs = [s.env for s in self.slots]
        self._mocap = np.stack([mocap_pos for mocap_pos, _, _ in self._inputs])
        self._prev = np.stack([e._prev_obs for e in envs]).astype(np.float64)
        self._consts = [{name: np.stack([np.asarray(getattr(envs[i], name), dtype=np.float64)
                                         for i in np.arange(n)[rows]]) for name in kernel.consts}
                        for kernel, rows in self._groups]
        self._success[:] = False
        self._done[:] = False
        self._t[:] = 0
        return self._obs.copy(), {"success": self._success.copy(), "position": self._position.copy()}

    def step(self, actions):
        n = self.num_envs
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(n, 4), -1.0, 1.0)
        active = ~self._done
        # Meta-World's set_xyz_action, over slots
        mocap = self._mocap + np.clip(a[:, :3], -1, 1) * self._action_scale
        mocap = np.clip(mocap, self._mocap_low, self._mocap_high)
        self._mocap = np.where(active[:, None], mocap, self._mocap)
        self._threads.run(self._step_chunk, self._mocap, a[:, 3].tolist(), active.tolist())

        common = self._common
        hand, right_claw, left_claw = common[:, 0], common[:, 1], common[:, 2]
        tcp = (common[:, 5] + common[:, 6]) / 2.0
        curr = np.zeros((n, 18))
        curr[:, 0:3] = hand
        curr[:, 3] = np.clip(_norm(right_claw - left_claw) / 0.1, 0.0, 1.0)
        curr[:, 4:7] = self._objpos
        if self._offset_rows.size:
            curr[self._offset_rows, 4:7] = self._objpos[self._offset_rows] + self._offsets
        if self._quat_rows.size:
            curr[self._quat_rows, 7:11] = self._orient[self._quat_rows, :4]
        if self._mat_rows.size:  # scipy's quaternion of each frame, all slots in one call
            curr[self._mat_rows, 7:11] = Rotation.from_matrix(
                self._orient[self._mat_rows].reshape(-1, 3, 3)).as_quat()
        raw = np.concatenate([curr, self._prev, np.zeros((n, 3))], -1)
        raw = np.clip(raw, self._obs_low, self._obs_high)
        reward = np.zeros(n)
        success = np.zeros(n, dtype=bool)
        for (kernel, rows), consts in zip(self._groups, self._consts):
            frame = Frame(raw=raw[rows], action=a[rows], hand=hand[rows], tcp=tcp[rows],
                          left_pad=common[rows, 3], right_pad=common[rows, 4],
                          sites=self._sites[rows], joints=self._joints[rows], c=consts)
            reward[rows], success[rows] = kernel.reward(frame)
        self._prev = np.where(active[:, None], curr, self._prev)
        self._t += active
        obs = (raw[:, :self._obs.shape[1]] * self._scale).astype(np.float32)
        self._obs = np.where(active[:, None], obs, self._obs)
        self._position = np.where(active[:, None],
                                  np.where(self._tcp_point[:, None], tcp, raw[:, 4:7]),
                                  self._position)
        self._success |= active & success
        terminated = active & success & self._terminate
        truncated = active & (self._t >= self._horizon)
        reward = np.where(active, reward, 0.0)
        self._done |= terminated | truncated
        return (self._obs.copy(), reward, terminated, truncated,
                {"success": self._success.copy(), "position": self._position.copy()})

    def close(self, **kwargs: Any) -> None:
        """Close every slot and give their memory back: glibc keeps freed MuJoCo buffers in its
        heap (its mmap threshold grows after the first large free), so a process that builds
        and closes these envs again and again (an evaluation per run, a matrix of runs) would
        grow by hundreds of MB each time; ``malloc_trim`` returns them."""
        self._threads.close()
        for s in self.slots:
            s.close()
        self.slots, self._readers, self._mjdata, self._inputs = [], [], [], []
        import gc
        import sys

        gc.collect()
        if sys.platform.startswith("linux"):
            try:
                import ctypes

                ctypes.CDLL("libc.so.6").malloc_trim(0)
            except (OSError, AttributeError):  # not glibc
                pass
