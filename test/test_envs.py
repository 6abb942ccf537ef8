"""The Gymnasium environments (weightlift_ros/envs): check_env, a PD policy through the torque
env equal to the core's run_trial bit for bit, a random policy replayed through run_trial, the
vector env equal to the plain env, the motor-program env equal to the kernel. (That the core
runs without gymnasium: test/test_extras.py.)"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pytest

from test.support.extras import optional_extra
from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.model.units import FloatArray, seconds
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.sim.judge import effort_increment
from weightlift_ros.sim.noise import SensorNoise

gym = optional_extra("gymnasium", "gymnasium", "rl")
from gymnasium.utils.env_checker import check_env  # noqa: E402

import weightlift_ros.envs as envs  # noqa: E402
from weightlift_ros.envs.program import MotorProgramEnv, program_vector  # noqa: E402
from weightlift_ros.envs.torque import TorqueEnv  # noqa: E402
from weightlift_ros.envs.vector import TorqueVectorEnv  # noqa: E402


@pytest.fixture(scope="module")
def world() -> World:
    return World.load()


@pytest.fixture(scope="module")
def program(world: World) -> MotorProgram:
    return imitation_program(world)


def _checked(env: Any) -> None:
    with warnings.catch_warnings():
        # the advice to normalise Box bounds: the task's units are the point of these envs
        warnings.simplefilter("ignore", UserWarning)
        check_env(env)


@pytest.mark.parametrize("env_id", [envs.TORQUE_ID, envs.PROGRAM_ID, envs.PROGRAM_DELTA_ID])
def test_check_env(env_id: str) -> None:
    env = gym.make(env_id)
    _checked(env.unwrapped)
    env.close()


def test_check_env_with_noise_and_frame_skip() -> None:
    _checked(TorqueEnv(noise=(0.01, 0.05), frame_skip=10, payload=2.0))


def _drive(env: TorqueEnv, program: MotorProgram, options: dict[str, Any] | None = None
           ) -> tuple[list[FloatArray], list[float], bool, bool, dict[str, Any]]:
    obs, _ = env.reset(seed=0, options=options)
    tau = np.zeros(3)
    seen, rewards = [obs], []
    while True:
        program.command(float(obs[6]), obs[:3], obs[3:6], tau)
        obs, r, terminated, truncated, info = env.step(tau)
        seen.append(obs)
        rewards.append(r)
        if terminated or truncated:
            return seen, rewards, terminated, truncated, info


# goal, a contact and a timeout, and a goal under sensor noise
@pytest.mark.parametrize("payload, noise, outcome", [
    (0.0, None, "goal"), (3.0, None, "contact:striped_obstacle"), (6.0, None, "timeout"),
    (0.0, SensorNoise(0.01, 0.05, 7), "goal")])
def test_pd_policy_equals_run_trial(world: World, program: MotorProgram, payload: float,
                                    noise: SensorNoise | None, outcome: str) -> None:
    ref = run_trial(world, program, payload, noise, record=True)
    assert ref.result.outcome == outcome and ref.trajectory is not None
    env = TorqueEnv(world, payload=payload, noise=noise)
    seen, rewards, terminated, truncated, info = _drive(
        env, program, {"noise_seed": noise.seed} if noise else None)
    r = ref.result
    assert info["trial"] == r.as_dict()
    assert len(rewards) == r.steps
    assert truncated == (outcome == "timeout") and terminated == (outcome != "timeout")
    obs = np.array(seen)
    assert np.array_equal(obs[:, :3], ref.trajectory.q)
    assert np.array_equal(obs[:, 3:6], ref.trajectory.qd)
    assert np.array_equal(obs[:, 6], ref.trajectory.t)
    # per step: minus the judge's effort integrand of the applied torque, bit for bit
    dt = seconds(world.arm.dt_ns)
    parts = [-effort_increment(tau, dt) for tau in ref.trajectory.tau[1:]]
    failure = world.task.failure_cost if outcome != "goal" else 0.0
    assert rewards[:-1] == parts[:-1]
    assert rewards[-1] == parts[-1] - failure
    effort = 0.0
    for p in parts:
        effort -= p
    assert effort == r.effort
    assert sum(rewards) == pytest.approx(-(r.effort + failure), abs=1e-9)


class _Replay:
    """A policy that plays back recorded torques, one per step."""

    def __init__(self, torques: list[FloatArray], dt_ns: int) -> None:
        self.torques = torques
        self.dt_ns = dt_ns

    def command(self, t: float, q: FloatArray, qd: FloatArray, out: FloatArray) -> FloatArray:
        out[:] = self.torques[round(t * 1e9) // self.dt_ns]
        return out


def test_random_policy_replays_through_run_trial(world: World) -> None:
    env = TorqueEnv(world, payload=1.0)
    env.action_space.seed(3)
    obs, _ = env.reset(seed=3)
    torques: list[FloatArray] = []
    total = 0.0
    while True:
        # beyond the box too: the plant saturates what the arm cannot apply
        a = 1.5 * env.action_space.sample()
        torques.append(a)
        obs, r, terminated, truncated, info = env.step(a)
        assert env.observation_space.contains(obs) and r <= 0.0
        total += r
        if terminated or truncated:
            break
    ref = run_trial(world, _Replay(torques, world.arm.dt_ns), 1.0).result
    assert info["trial"] == ref.as_dict()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3))


def test_reset_options_and_bad_input(world: World) -> None:
    env = TorqueEnv(world)
    obs, _ = env.reset(options={"payload": 2.5})
    assert obs[7] == 2.5 and env.payload == 2.5
    with pytest.raises(ValueError, match="payload"):
        env.reset(options={"payload": -1.0})
    with pytest.raises(ValueError, match="frame_skip"):
        TorqueEnv(world, frame_skip=0)
    with pytest.raises(ValueError, match="render_mode"):
        TorqueEnv(world, render_mode="human")
    # the same seed, the same noisy trial
    noisy = TorqueEnv(world, noise=(0.01, 0.05))
    a, _ = noisy.reset(seed=11)
    b, _ = noisy.reset(seed=11)
    c, _ = noisy.reset(seed=12)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_frame_skip_holds_the_action(world: World) -> None:
    one, ten = TorqueEnv(world), TorqueEnv(world, frame_skip=10)
    one.reset(seed=0)
    ten.reset(seed=0)
    a = np.array([20.0, -10.0, 5.0])
    total = 0.0
    for _ in range(10):
        obs1, r, *_ = one.step(a)
        total += r
    obs10, r10, *_ = ten.step(a)
    assert np.array_equal(obs1, obs10) and r10 == total


@pytest.mark.parametrize("noisy, skip", [(False, 1), (True, 1), (False, 5)])
def test_vector_env_equals_plain_env(world: World, program: MotorProgram, noisy: bool,
                                     skip: int) -> None:
    """Sub-envs at different payloads: every observation, reward and flag of the batch equals
    the plain env's - with sensor noise over each sub-env's first trial, without it also
    through the autoreset (whose noise seed is the vector env's own draw)."""
    payloads = [0.0, 3.0, 1.0]
    seeds = [5, 6, 7]
    noise = SensorNoise(0.01, 0.05) if noisy else None
    vec = TorqueVectorEnv(num_envs=3, world=world, noise=noise, frame_skip=skip)
    plain = [TorqueEnv(world, noise=noise, frame_skip=skip) for _ in payloads]
    obs, _ = vec.reset(options={"payload": payloads, "noise_seed": seeds})
    pobs = [e.reset(options={"payload": p, "noise_seed": s})[0]
            for e, p, s in zip(plain, payloads, seeds, strict=True)]
    assert np.array_equal(obs, np.array(pobs))
    tau = np.zeros((3, 3))
    ended = [False] * 3
    compared = [True] * 3
    outcomes: list[str] = []
    for _ in range(2400 // skip):   # 2.4 s: the goal at 2.2 s; the contact (1.1 s), a restart
        for i in range(3):
            program.command(float(obs[i, 6]), obs[i, :3], obs[i, 3:6], tau[i])
        obs, rew, term, trunc, info = vec.step(tau)
        for i, e in enumerate(plain):
            if ended[i]:
                # next-step autoreset: a fresh trial, no reward
                assert obs[i, 6] == 0.0 and rew[i] == 0.0 and not (term[i] or trunc[i])
                ended[i] = False
                compared[i] = not noisy
                assert np.array_equal(obs[i], e.reset(options={"payload": payloads[i]})[0]) \
                    or noisy
                continue
            if not compared[i]:
                ended[i] = bool(term[i] or trunc[i])
                continue
            o, r, te, tr, inf = e.step(tau[i])
            assert np.array_equal(obs[i], o) and rew[i] == r and (term[i], trunc[i]) == (te, tr)
            if te or tr:
                assert info["outcome"][i] == inf["trial"]["outcome"]
                assert info["effort"][i] == inf["trial"]["effort"]
                outcomes.append(inf["trial"]["outcome"])
                ended[i] = True
    assert "contact:striped_obstacle" in outcomes
    assert "goal" in outcomes or skip > 1      # a held torque is not the PD program's


def test_vector_same_step_autoreset(world: World) -> None:
    vec = TorqueVectorEnv(num_envs=2, world=world, autoreset_mode="SameStep", frame_skip=10)
    plain = TorqueEnv(world, frame_skip=10)
    vec.reset()
    plain.reset()
    push = np.array([[50.0, 50.0, 50.0], [0.0, 0.0, 0.0]])     # env 0 hits something soon
    for _ in range(500):
        obs, rew, term, trunc, info = vec.step(push)
        o, r, te, tr, _ = plain.step(push[0])
        assert rew[0] == r and (term[0], trunc[0]) == (te, tr)
        if te or tr:
            assert info["_final_obs"].tolist() == [True, False]
            assert np.array_equal(info["final_obs"][0], o)
            assert obs[0, 6] == 0.0 and obs[1, 6] > 0.0     # env 0 restarted, env 1 goes on
            break
        assert np.array_equal(obs[0], o)
    else:
        pytest.fail("full torque never ended the trial")
    with pytest.raises(ValueError, match="autoreset_mode"):
        TorqueVectorEnv(world=world, autoreset_mode="Disabled")


def test_make_vec(world: World) -> None:
    vec = gym.make_vec(envs.TORQUE_ID, num_envs=2, vectorization_mode="vector_entry_point")
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (2, 8) and vec.action_space.shape == (2, 3)
    obs, rew, *_ = vec.step(np.full((2, 3), 10.0))
    assert obs[0, 6] == seconds(world.arm.dt_ns) and np.all(rew < 0.0)
    vec.close()


def test_program_env_is_one_kernel_trial(world: World, program: MotorProgram) -> None:
    env = MotorProgramEnv(world, payload=2.0, program=program)
    obs, _ = env.reset(seed=0)
    x = program_vector(program)
    assert x.size == 26 and np.array_equal(obs[:26], x) and obs[26] == 2.0
    rng = np.random.default_rng(1)
    a = x + rng.normal(0.0, 0.05, x.size)
    _, reward, terminated, truncated, info = env.step(a)
    ref = Kernel(world).evaluate(env.program_of(a), 2.0)[0]
    assert reward == -ref.cost and terminated and not truncated and info["trial"] == ref.as_dict()
    assert np.array_equal(program_vector(env.program_of(a)), a)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(a)
    delta = MotorProgramEnv(world, payload=0.0, program=program, delta=True)
    delta.reset()
    _, reward, *_ = delta.step(np.zeros(26))
    assert reward == -Kernel(world).evaluate(program, 0.0)[0].cost
    hi = delta.bounds[1]
    assert np.array_equal(program_vector(delta.program_of(np.full(26, 1e3))), hi)
    with pytest.raises(ValueError, match="action"):
        delta.program_of(np.zeros(5))


def test_render_draws_the_arm(world: World) -> None:
    env = TorqueEnv(world, render_mode="rgb_array")
    env.reset(seed=0)
    a = env.render()
    for _ in range(300):
        env.step(np.array([50.0, 0.0, 0.0]))
    b = env.render()
    assert a.shape == (400, 400, 3) and a.dtype == np.uint8
    assert len(np.unique(a.reshape(-1, 3), axis=0)) > 3     # arena, arm, goal, background
    assert np.count_nonzero(np.any(a != b, axis=2)) > 100    # the arm moved
    env.close()
