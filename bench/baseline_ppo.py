"""An RL baseline on the torque env: PPO from skrl (its JAX backend, CPU; no torch), on the
compiled vector env at 0 kg, then its mean action run as one trial through the plain env.

    pip install .[rl-baseline]          # skrl[jax]: jax, flax, optax - about 0.5 GB, no torch
    nice -n 10 .venv/bin/python bench/baseline_ppo.py [--timesteps 20000] [--num-envs 16]
        [--frame-skip 10] [--init-std 15] [--seed 1] [--json]

The agent acts every ``--frame-skip`` ms (10: 500 decisions per 5 s trial); it sees the
measured q, qd, t and the payload, standardised by skrl's running scaler, and its reward is the
env's (-sum|tau| dt per step, -failure cost when a trial fails), scaled by REWARD_SCALE for the
value network. ``--timesteps`` counts vector steps (each one step of every sub-env). Prints
the training episodes' outcomes, and the greedy policy's trial: outcome, effort and the judge's
cost.
"""

from __future__ import annotations

import argparse
import collections
import json
import time
from typing import Any

import numpy as np

REWARD_SCALE = 0.01


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--timesteps", type=int, default=20000, help="vector steps of training")
    ap.add_argument("--num-envs", type=int, default=16)
    ap.add_argument("--frame-skip", type=int, default=10, help="plant steps (ms) per action")
    ap.add_argument("--payload", type=float, default=0.0)
    ap.add_argument("--init-std", type=float, default=15.0, help="initial action std (Nm)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()

    import jax
    from skrl import config
    from skrl.agents.jax.ppo import PPO, PPO_CFG
    from skrl.envs.wrappers.jax import wrap_env
    from skrl.memories.jax import RandomMemory
    from skrl.resources.preprocessors.jax import RunningStandardScaler
    from skrl.trainers.jax import SequentialTrainer
    from skrl.utils import set_seed
    from skrl.utils.model_instantiators.jax import deterministic_model, gaussian_model

    from weightlift_ros.envs.torque import TorqueEnv
    from weightlift_ros.envs.vector import TorqueVectorEnv

    config.jax.backend = "jax"
    set_seed(a.seed)
    raw = TorqueVectorEnv(num_envs=a.num_envs, payload=a.payload, frame_skip=a.frame_skip,
                          autoreset_mode="SameStep")
    env = wrap_env(raw, wrapper="gymnasium")
    device = env.device
    limit = raw.world.arm.torque_limit
    net = [{"name": "net", "input": "OBSERVATIONS", "layers": [64, 64], "activations": "tanh"}]
    models = {
        "policy": gaussian_model(observation_space=env.observation_space,
                                 action_space=env.action_space, device=device, clip_actions=True,
                                 initial_log_std=float(np.log(a.init_std)), network=net,
                                 output=f"{limit} * tanh(ACTIONS)"),
        "value": deterministic_model(observation_space=env.observation_space,
                                     action_space=env.action_space, device=device, network=net,
                                     output="ONE"),
    }
    for m in models.values():
        m.init_state_dict(role="")
    rollouts = 64
    memory = RandomMemory(memory_size=rollouts, num_envs=a.num_envs, device=device)
    cfg = PPO_CFG(rollouts=rollouts, learning_epochs=8, mini_batches=4, discount_factor=0.995,
                  gae_lambda=0.95, learning_rate=3e-4, entropy_loss_scale=0.0,
                  observation_preprocessor=RunningStandardScaler,
                  observation_preprocessor_kwargs={"size": env.observation_space,
                                                   "device": device},
                  rewards_shaper=lambda r, *args, **kw: r * REWARD_SCALE)
    cfg.experiment.write_interval = 0
    cfg.experiment.checkpoint_interval = 0
    agent = PPO(models=models, memory=memory, observation_space=env.observation_space,
                action_space=env.action_space, device=device, cfg=cfg)

    outcomes: collections.Counter[str] = collections.Counter()
    efforts: list[float] = []
    step = raw.step

    def counting_step(actions: Any) -> Any:
        out = step(actions)
        info = out[4]
        if "outcome" in info:
            for i in np.flatnonzero(info["_outcome"]):
                outcomes[str(info["outcome"][i])] += 1
                if info["outcome"][i] == "goal":
                    efforts.append(float(info["effort"][i]))
        return out

    raw.step = counting_step    # type: ignore[method-assign]
    t0 = time.monotonic()
    trainer = SequentialTrainer(env=env, agents=agent,
                                cfg={"timesteps": a.timesteps, "headless": True,
                                     "disable_progressbar": a.json})
    trainer.train()
    wall = time.monotonic() - t0

    # the greedy policy (the Gaussian's mean) as one trial of the plain env
    agent.enable_training_mode(False)
    plain = TorqueEnv(payload=a.payload, frame_skip=a.frame_skip)
    obs, _ = plain.reset(seed=a.seed)
    ret = 0.0
    while True:
        x = jax.numpy.asarray(obs[None, :], dtype=jax.numpy.float32)
        _, outputs = agent.act(x, None, timestep=0, timesteps=1)
        act = np.asarray(outputs["mean_actions"], dtype=np.float64)[0]
        obs, r, terminated, truncated, info = plain.step(act)
        ret += r
        if terminated or truncated:
            break
    out = {"timesteps": a.timesteps, "env_steps": a.timesteps * a.num_envs,
           "plant_steps": a.timesteps * a.num_envs * a.frame_skip, "num_envs": a.num_envs,
           "frame_skip": a.frame_skip, "init_std": a.init_std, "payload": a.payload,
           "seed": a.seed, "wall_s": wall,
           "training_outcomes": dict(outcomes),
           "training_goal_effort_min": min(efforts) if efforts else None,
           "greedy_trial": info["trial"], "greedy_return": ret}
    if a.json:
        print(json.dumps(out))
        return
    print(f"PPO (skrl, JAX) on the torque env at {a.payload:g} kg: {a.timesteps} x {a.num_envs} "
          f"steps of {a.frame_skip} ms in {wall:.0f} s")
    print(f"  training episodes: {dict(outcomes)}; least effort of a goal: "
          f"{out['training_goal_effort_min']}")
    t = info["trial"]
    print(f"  greedy policy: {t['outcome']} after {t['duration']:.3f} s, effort {t['effort']:.1f} "
          f"Nm*s, cost {t['cost']:.1f}, return {ret:.1f}")


if __name__ == "__main__":
    main()
