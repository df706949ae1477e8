"""Planner speed: environment steps per second, policy, shield and DWA latency, optionally DRL-DCLP vs DWA.

    .venv/bin/python benchmarks/bench_planner.py [--policy RUN/policy.zip --fov-deg 80 [--low-lying]] [--repeats 3]

Prints markdown tables (mean +- std over repeats). The baseline of the batched environment is the same
world stepped one environment at a time through the Gymnasium interface. Latency is measured on one core.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import time
from dataclasses import replace

import numpy as np
import torch
from stable_baselines3 import SAC

from agninav.planner.dclp import DclpPlanner, DclpSACPolicy, SB3BatchedEnv, load_sac, make_sac
from agninav.planner.dwa import DWAPlanner
from agninav.planner.env import OBS, BatchedNavEnv, EnvConfig, NavEnv
from agninav.planner.evaluate import dwa_actions, fixed_episodes, run, sac_actions
from agninav.planner.seen import SeenSpace
from agninav.planner.shield import SafetyShield, ShieldConfig


def env_rate(n: int, seconds: float) -> float:
    env = BatchedNavEnv(n, seed=0)
    env.reset()
    rng = np.random.default_rng(0)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        env.step(rng.uniform(-1, 1, (n, 2)))
        steps += n
    return steps / (time.perf_counter() - start)


def gym_rate(seconds: float) -> float:
    env = NavEnv()
    env.reset(seed=0)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def sac_with_replay(policy: type | str, config: EnvConfig) -> SAC:
    """A DRL-DCLP SAC model of ``policy`` class whose replay buffer holds 400 steps of random actions."""
    model = make_sac(
        SB3BatchedEnv(BatchedNavEnv(8, config, seed=0)), config, seed=0, policy=policy, learning_starts=400
    )
    model.learn(400)
    return model


def latency_ms(fn, calls: int = 300) -> float:
    fn()
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - start) / calls * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policy", help="a trained policy.zip to evaluate against DWA")
    parser.add_argument("--fov-deg", type=float, default=80.0, help="scan field of view of the policy")
    parser.add_argument("--low-lying", action="store_true", help="evaluate in worlds with low-lying obstacles")
    parser.add_argument("--per-cell", type=int, default=10, help="evaluation episodes per (group, difficulty)")
    parser.add_argument("--repeats", type=int, default=3, help="repeats (default 3)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    config = EnvConfig(fov_deg=args.fov_deg, low_lying=args.low_lying)
    model = make_sac(SB3BatchedEnv(BatchedNavEnv(2, config)), config, seed=0)
    if args.policy:
        model = load_sac(args.policy)
    planner = DclpPlanner(model, config)
    unshielded = DclpPlanner(model, config, shield=None)
    shield = SafetyShield(config.bin_angles(), config.range_max)
    seen_shield = SafetyShield(config.bin_angles(), config.range_max, ShieldConfig(seen_only="always"))
    seen = SeenSpace(1)
    seen.add(np.full((1, 64), np.inf), config.bin_angles(), np.array([[0.3, 0.3, 0.3]]))  # an open view seen
    wall = np.full(64, 0.6)  # 0.6 m ahead: 1 m/s must be replaced
    # A full memory (50 keyframes x 64 points) of a corridor, its walls 0.8 m either side of the robot.
    along = np.linspace(-2.5, 2.5, 1600)
    remembered = np.concatenate([np.stack([along, np.full_like(along, side)], -1) for side in (0.8, -0.8)])
    fast = (np.array([1.0, 0.0]), np.array([0.3, 0.3, 0.3]), np.array([1.0, 2.0, 1.0, 4.0]))
    dwa = DWAPlanner(config.bin_angles(), config.range_max)
    obs = BatchedNavEnv(1, config, seed=1).reset()[0]
    goal = np.array([obs[OBS["goal"]][0] * obs[OBS["goal"]][2], obs[OBS["goal"]][0] * obs[OBS["goal"]][1]])
    call = (obs[OBS["scan"]], goal, obs[OBS["velocity"]], obs[OBS["footprint"]], obs[OBS["limits"]])
    actor = model.policy.actor
    sb3_sac, dclp_sac = sac_with_replay("MlpPolicy", config), sac_with_replay(DclpSACPolicy, config)
    batch = torch.as_tensor(obs[None])

    def actor_forward():
        with torch.no_grad():
            actor(batch, deterministic=True)

    measurements = {
        "env steps/s, batched N=64": lambda: env_rate(64, 2.0),
        "env steps/s, batched N=8": lambda: env_rate(8, 2.0),
        "env steps/s, Gymnasium N=1 (baseline)": lambda: gym_rate(2.0),
        "DRL-DCLP actor forward, ms": lambda: latency_ms(actor_forward),
        "DclpPlanner.act without the shield (checks + memory + forward), ms": lambda: latency_ms(
            lambda: unshielded.act(*call)
        ),
        "DclpPlanner.act with the shield as deployed (command kept), ms": lambda: latency_ms(
            lambda: planner.act(*call)
        ),
        "shield replacing a command (7 x 15 window, 3,200 memory points), ms": lambda: latency_ms(
            lambda: shield.filter((1.0, 0.0), wall, *fast, remembered), 100
        ),
        "the same, every rollout also over seen floor (seen_only always), ms": lambda: latency_ms(
            lambda: seen_shield.filter((1.0, 0.0), wall, *fast, remembered, 0, seen), 100
        ),
        "DWA act, ms": lambda: latency_ms(lambda: dwa.act(*call), 100),
        "SAC gradient step (batch 128), SB3's MlpPolicy (baseline), ms": lambda: latency_ms(
            lambda: sb3_sac.train(gradient_steps=1, batch_size=128), 50
        ),
        "SAC gradient step (batch 128), DclpSACPolicy (training), ms": lambda: latency_ms(
            lambda: dclp_sac.train(gradient_steps=1, batch_size=128), 50
        ),
    }
    print(f"commit {commit or 'unknown'}, {args.repeats} repeats, one torch thread\n")
    print("| measurement | value |\n|---|---|")
    for name, fn in measurements.items():
        values = [fn() for _ in range(args.repeats)]
        print(f"| {name} | {statistics.mean(values):,.2f} +- {statistics.pstdev(values):,.2f} |")
    if args.policy:
        episodes = fixed_episodes(args.per_cell)
        shielded = replace(config, shield=True)
        for name, actions, world in (
            ("DRL-DCLP", sac_actions(model), config),
            ("DRL-DCLP+shield", sac_actions(model), shielded),
            ("DWA", dwa_actions(config), config),
        ):
            print(f"\n{run(actions, episodes, world).table(name)}")


if __name__ == "__main__":
    main()
