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
tests/unit/test_sawyer_batch.py compares the two step for step.

Kernels exist for reach-v3 and push-v3 (mw-reach2, mw-push2); :func:`batched` says whether a
suite's tasks all have one.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from mtirl_tasks._mujoco_batch import MujocoVectorEnv, _split, default_threads
from scipy.spatial.transform import Rotation

_MOCAP_QUAT = np.array([1.0, 0.0, 1.0, 0.0])


def _norm(d: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis, summed in index order (as ``np.linalg.norm`` of a
    short vector; the tests check the two agree)."""
    total = d[..., 0] * d[..., 0]
    for k in range(1, d.shape[-1]):
        total = total + d[..., k] * d[..., k]
    return np.sqrt(total)


def tolerance(x: np.ndarray, lower: float, upper: float, margin: np.ndarray,
              value_at_margin: float = 0.1) -> np.ndarray:
    """Meta-World's ``reward_utils.tolerance`` with the ``long_tail`` sigmoid, over arrays (the
    margin per slot): 1 inside [lower, upper], else 1 / ((d scale)^2 + 1) with d the distance to
    the nearest bound over the margin, scale = sqrt(1 / value_at_margin - 1); 0 outside when the
    margin is 0."""
    x = np.asarray(x, dtype=np.float64)
    margin = np.broadcast_to(np.asarray(margin, dtype=np.float64), x.shape)
    in_bounds = (lower <= x) & (x <= upper)
    scale = np.sqrt(1 / value_at_margin - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(x < lower, lower - x, x - upper) / margin
        tail = 1 / ((d * scale) ** 2 + 1)
    return np.where(in_bounds, 1.0, np.where(margin == 0, 0.0, tail))


def hamacher(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Meta-World's ``hamacher_product``: a b / (a + b - a b), 0 where that denominator is 0."""
    denominator = a + b - (a * b)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(denominator > 0, (a * b) / np.where(denominator > 0, denominator, 1.0), 0.0)


class _Frame:
    """What one step leaves for the kernels: [n, 3] positions of the slots stepped."""

    def __init__(self, hand, right_claw, left_claw, obj, tcp, left_pad, right_pad, quat):
        self.hand, self.right_claw, self.left_claw, self.obj = hand, right_claw, left_claw, obj
        self.tcp, self.left_pad, self.right_pad, self.quat = tcp, left_pad, right_pad, quat


def _reach_reward(obs: np.ndarray, action: np.ndarray, f: _Frame,
                  c: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """reach-v3's v2 reward and success: 10 tolerance(|tcp - target|, (0, 0.05),
    |hand_init - target|), success |tcp - target| <= 0.05."""
    tcp_to_target = _norm(f.tcp - c["target"])
    in_place_margin = _norm(c["hand_init"] - c["target"])
    in_place = tolerance(tcp_to_target, 0.0, 0.05, in_place_margin)
    return 10 * in_place, tcp_to_target <= 0.05


def _caging(action: np.ndarray, obj: np.ndarray, f: _Frame, c: dict[str, np.ndarray], *,
            obj_radius: float, pad_success_thresh: float, xz_thresh: float,
            desired_gripper_effort: float = 1.0, high_density: bool = False) -> np.ndarray:
    """``SawyerXYZEnv._gripper_caging_reward`` (its high-density variant when asked), over slots."""
    pad_y = np.stack([f.left_pad[:, 1], f.right_pad[:, 1]], -1)
    pad_to_obj = np.abs(pad_y - obj[:, 1:2])
    pad_to_objinit = np.abs(pad_y - c["obj_init"][:, 1:2])
    margin = np.abs(pad_to_objinit - pad_success_thresh)
    lr = [tolerance(pad_to_obj[:, i], obj_radius, pad_success_thresh, margin[:, i])
          for i in range(2)]
    caging_y = hamacher(lr[0], lr[1])
    xz = [0, 2]
    xz_margin = _norm(c["obj_init"][:, xz] - c["init_tcp"][:, xz]) - xz_thresh
    caging_xz = tolerance(_norm(f.tcp[:, xz] - obj[:, xz]), 0.0, xz_thresh, xz_margin)
    gripper_closed = np.minimum(np.maximum(0, action[:, -1]), desired_gripper_effort) / desired_gripper_effort
    caging = hamacher(caging_y, caging_xz)
    gripping = np.where(caging > 0.97, gripper_closed, 0.0)
    caging_and_gripping = hamacher(caging, gripping)
    if high_density:
        caging_and_gripping = (caging_and_gripping + caging) / 2
    return caging_and_gripping


def _push_reward(obs: np.ndarray, action: np.ndarray, f: _Frame,
                 c: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """push-v3's v2 reward and success (``SawyerPushEnvV3.compute_reward``): 2 x caging;
    plus 1 + that + 5 x in_place once the tool centre is within 0.02 of the puck with the
    gripper open; 10 within the 0.05 target radius, which is also success."""
    obj, tcp_opened = obs[:, 4:7], obs[:, 3]
    tcp_to_obj = _norm(obj - f.tcp)
    target_to_obj = _norm(obj - c["target"])
    target_to_obj_init = _norm(c["obj_init"] - c["target"])
    in_place = tolerance(target_to_obj, 0.0, 0.05, target_to_obj_init)
    grasped = _caging(action, obj, f, c, obj_radius=0.015, pad_success_thresh=0.05,
                      xz_thresh=0.005, high_density=True)
    reward = 2 * grasped
    reward = np.where((tcp_to_obj < 0.02) & (tcp_opened > 0),
                      reward + (1.0 + reward + 5.0 * in_place), reward)
    reward = np.where(target_to_obj < 0.05, 10.0, reward)
    return reward, target_to_obj <= 0.05


KERNELS: dict[str, Callable[..., tuple[np.ndarray, np.ndarray]]] = {
    "reach-v3": _reach_reward,
    "push-v3": _push_reward,
}
"""Meta-World environment name -> its reward and success over slots."""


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
    the observation and the task's point."""
    import gymnasium as gym
    import mujoco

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
        from mtirl_tasks.sawyer import OBS_DIM

        super().__init__(task_ids, OBS_DIM, 4)
        import mujoco

        self._mujoco = mujoco
        self.slots = [make_slot(int(t)) for t in self.task_ids]
        n = self.num_envs
        first = self.slots[0]
        self._kernels = []
        for name in sorted({s.spec_task.env_name for s in self.slots}):
            rows = np.array([s.spec_task.env_name == name for s in self.slots])
            if name not in KERNELS:
                raise ValueError(f"no batched stepping for {name}")
            self._kernels.append((KERNELS[name], rows))
        self._scale = first._scale
        self._tcp_point = np.array([s.spec_task.point == "tcp" for s in self.slots])
        env = first.env
        self._action_scale = float(env.action_scale)
        self._mocap_low, self._mocap_high = env.mocap_low.copy(), env.mocap_high.copy()
        space = env.sawyer_observation_space
        self._obs_low, self._obs_high = space.low.copy(), space.high.copy()
        self._frame_skip = int(env.frame_skip)
        self._terminate = bool(first.terminate_on_success)
        self._horizon = int(first.horizon)
        self._ids = []
        for s in self.slots:
            m = s.env.model
            self._ids.append(dict(
                hand=m.body("hand").id, right_claw=m.body("rightclaw").id,
                left_claw=m.body("leftclaw").id, obj=m.body("obj").id,
                left_pad=m.body("leftpad").id, right_pad=m.body("rightpad").id,
                obj_geom=m.geom("objGeom").id, right_site=m.site("rightEndEffector").id,
                left_site=m.site("leftEndEffector").id,
                mocap=int(m.body_mocapid[m.body("mocap").id])))
        self._views = [(s.env.model, s.env.data, s.env.data.xpos, s.env.data.site_xpos,
                        s.env.data.geom_xmat) for s in self.slots]
        self._bodies = np.zeros((n, 6, 3))  # hand, right claw, left claw, obj, left pad, right pad
        self._sites = np.zeros((n, 2, 3))  # right, left end effector
        self._xmat = np.zeros((n, 9))
        self._mocap = np.zeros((n, 3))
        self._prev = np.zeros((n, 18))
        self._obs = np.zeros((n, OBS_DIM), np.float32)
        self._success = np.zeros(n, dtype=bool)
        self._position = np.zeros((n, 3))
        self._done = np.ones(n, dtype=bool)
        self._t = np.zeros(n, dtype=np.int64)
        self._consts: dict[str, np.ndarray] = {}
        self.threads = default_threads() if threads <= 0 else int(threads)
        self._chunks = _split(n, self.threads)
        self._pool = (ThreadPoolExecutor(len(self._chunks) - 1, thread_name_prefix="mtirl-mw")
                      if len(self._chunks) > 1 else None)

    # -- per slot, on the threads ------------------------------------------------------------
    def _gather(self, i: int) -> None:
        _, _, xpos, site_xpos, geom_xmat = self._views[i]
        ids = self._ids[i]
        b = self._bodies[i]
        b[0], b[1], b[2] = xpos[ids["hand"]], xpos[ids["right_claw"]], xpos[ids["left_claw"]]
        b[3], b[4], b[5] = xpos[ids["obj"]], xpos[ids["left_pad"]], xpos[ids["right_pad"]]
        self._sites[i, 0] = site_xpos[ids["right_site"]]
        self._sites[i, 1] = site_xpos[ids["left_site"]]
        self._xmat[i] = geom_xmat[ids["obj_geom"]]

    def _step_chunk(self, lo: int, hi: int, mocap: np.ndarray, grip: np.ndarray,
                    active: np.ndarray) -> None:
        mj_step, mj_forward, k = self._mujoco.mj_step, self._mujoco.mj_forward, self._frame_skip
        for i in range(lo, hi):
            if not active[i]:
                continue
            m, d = self._views[i][:2]
            j = self._ids[i]["mocap"]
            d.mocap_pos[j] = mocap[i]
            d.mocap_quat[j] = _MOCAP_QUAT
            d.ctrl[0] = grip[i]
            d.ctrl[1] = -grip[i]
            mj_step(m, d, k)
            mj_forward(m, d)
            self._gather(i)

    def _reset_chunk(self, lo: int, hi: int, seeds: list[int | None]) -> None:
        for i in range(lo, hi):
            obs, position = reset_once(self.slots[i], seeds[i])
            self._obs[i] = obs
            self._position[i] = position
            self._gather(i)

    def _run(self, fn: Callable[..., None], *args: Any) -> None:
        if self._pool is None:
            fn(*self._chunks[0], *args)
            return
        futures = [self._pool.submit(fn, lo, hi, *args) for lo, hi in self._chunks[1:]]
        fn(*self._chunks[0], *args)
        for f in futures:
            f.result()

    # -- the vector env -------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        n = self.num_envs
        seeds: list[int | None] = [None] * n if seed is None else [int(seed) + i for i in range(n)]
        self._run(self._reset_chunk, seeds)
        envs = [s.env for s in self.slots]
        self._mocap = np.stack([e.data.mocap_pos[ids["mocap"]] for e, ids in zip(envs, self._ids)])
        self._prev = np.stack([e._prev_obs for e in envs]).astype(np.float64)
        self._consts = {
            "target": np.stack([np.asarray(e._target_pos, dtype=np.float64) for e in envs]),
            "obj_init": np.stack([np.asarray(e.obj_init_pos, dtype=np.float64) for e in envs]),
            "init_tcp": np.stack([np.asarray(e.init_tcp, dtype=np.float64) for e in envs]),
            "hand_init": np.stack([np.asarray(e.hand_init_pos, dtype=np.float64) for e in envs]),
        }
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
        self._run(self._step_chunk, self._mocap, a[:, 3].copy(), active)

        b = self._bodies
        tcp = (self._sites[:, 0] + self._sites[:, 1]) / 2.0
        gripper = np.clip(_norm(b[:, 1] - b[:, 2]) / 0.1, 0.0, 1.0)
        quat = Rotation.from_matrix(self._xmat.reshape(n, 3, 3)).as_quat()
        curr = np.zeros((n, 18))
        curr[:, 0:3], curr[:, 3], curr[:, 4:7], curr[:, 7:11] = b[:, 0], gripper, b[:, 3], quat
        raw = np.concatenate([curr, self._prev, np.zeros((n, 3))], -1)
        raw = np.clip(raw, self._obs_low, self._obs_high)
        frame = _Frame(b[:, 0], b[:, 1], b[:, 2], b[:, 3], tcp, b[:, 4], b[:, 5], quat)
        reward = np.zeros(n)
        success = np.zeros(n, dtype=bool)
        for kernel, rows in self._kernels:
            r, s = kernel(raw[rows], a[rows], _Frame(*(v[rows] for v in vars(frame).values())),
                          {k: v[rows] for k, v in self._consts.items()})
            reward[rows], success[rows] = r, s
        self._prev = np.where(active[:, None], curr, self._prev)
        self._t += active
        obs = (raw[:, :36] * self._scale).astype(np.float32)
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
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        for s in self.slots:
            s.close()


def compare_with_metaworld(suite: str, starts: int, steps: int, seed: int = 0,
                           threads: int = 0, episodes: int = 2) -> dict[str, Any]:
    """Step `starts` slots per task of `suite` in a :class:`SawyerBatchVectorEnv` and, beside it,
    in Meta-World's own environments (:class:`~mtirl_tasks.sawyer.SawyerTaskEnv` slots of a
    :class:`~mtirl.vector.WorkerVectorEnv` in this process): `episodes` episodes of up to `steps`
    steps (the horizon), the first from ``reset(seed=seed)``, the next from ``reset()`` (each
    slot goes on with its own stream). Every other slot takes random actions in [-1.5, 1.5]
    (clipped by both); the others follow Meta-World's scripted expert with noise, so that
    episodes end in success and the terminations are compared too. Raises AssertionError at the
    first difference in an observation, a flag, ``success`` or ``position``; returns the largest
    reward difference in units in the last place (``reward_ulps``), the slot-steps compared and
    the terminations."""
    import functools

    import torch
    from mtirl_tasks.sawyer import SUITE_TASKS, MetaWorldExpert, SawyerTaskEnv

    from mtirl.vector import WorkerVectorEnv

    kw = dict(suite=suite, horizon=steps, hand_jitter=(0.05, 0.025, 0.025), object_jitter=0.03,
              terminate_on_success=True, position_scale=10.0)
    n_tasks = len(SUITE_TASKS[suite]())
    task_ids = np.repeat(np.arange(n_tasks), starts)
    batch = SawyerBatchVectorEnv(lambda t: SawyerTaskEnv(t, **kw), task_ids, threads=threads)
    ref = WorkerVectorEnv([functools.partial(SawyerTaskEnv, int(t), **kw) for t in task_ids],
                          task_ids, workers=0)
    expert = MetaWorldExpert(suite, 10.0)
    context = torch.nn.functional.one_hot(torch.as_tensor(task_ids), n_tasks).float()
    rng = np.random.default_rng(seed)
    led = (np.arange(len(task_ids)) % 2 == 0)[:, None]
    stats = {"reward_ulps": 0.0, "slot_steps": 0, "terminations": 0}

    def episode(number: int) -> None:
        first = seed if number == 0 else None
        got, want = batch.reset(seed=first), ref.reset(seed=first)
        assert np.array_equal(got[0], want[0]), f"episode {number}: reset observations differ"
        assert np.array_equal(got[1]["position"], want[1]["position"])
        obs, running = want[0], np.ones(len(task_ids), dtype=bool)
        for t in range(steps):
            scripted = expert.act(torch.as_tensor(obs), context, deterministic=True).numpy()
            noise = rng.uniform(-1.5, 1.5, scripted.shape)
            actions = np.where(led, scripted + 0.3 * noise, noise).astype(np.float32)
            got, want = batch.step(actions), ref.step(actions)
            where = f"episode {number}, step {t}"
            for k, name in ((0, "observation"), (2, "terminated"), (3, "truncated")):
                assert np.array_equal(got[k], want[k]), f"{where}: {name} differs"
            for key in ("success", "position"):
                assert np.array_equal(got[4][key], want[4][key]), f"{where}: {key} differs"
            ulps = np.abs(got[1] - want[1]) / np.spacing(np.maximum(np.abs(want[1]), 1e-300))
            stats["reward_ulps"] = max(stats["reward_ulps"], float(ulps.max()))
            stats["slot_steps"] += int(running.sum())
            stats["terminations"] += int(want[2].sum())
            running &= ~(want[2] | want[3])
            obs = want[0]

    try:
        for number in range(episodes):
            episode(number)
    finally:
        batch.close()
        ref.close()
    return stats
