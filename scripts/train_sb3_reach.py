"""Train a small Stable-Baselines3 policy on finsim/UUVReach-v0 for a few thousand steps.

An example of plugging finsim into an RL library, not part of CI. Needs the 'gym' extra
and stable-baselines3 (``pip install "finsim[gym]" stable-baselines3``). One step is one
flapping cycle (~30 ms of wall time with the shipped LSTM plant), so the default 3000
steps take a couple of minutes on one core.

    python scripts/train_sb3_reach.py --steps 3000 --out results/sb3_reach.zip
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="environment steps (flapping cycles)")
    parser.add_argument("--algo", choices=("SAC", "PPO", "TD3"), default="SAC", help="SB3 algorithm")
    parser.add_argument("--episode-cycles", type=int, default=40, help="cycles per episode")
    parser.add_argument("--seed", type=int, default=0, help="seed of the env and the policy")
    parser.add_argument("--out", type=Path, default=Path("results/sb3_reach.zip"), help="policy file")
    args = parser.parse_args(argv)
    try:
        import stable_baselines3 as sb3
    except ImportError:
        print("train_sb3_reach: needs stable-baselines3: pip install stable-baselines3", file=sys.stderr)
        return 2
    import gymnasium

    import finsim.gym  # noqa: F401  (registers finsim/UUVReach-v0)

    env = gymnasium.make("finsim/UUVReach-v0", episode_cycles=args.episode_cycles)
    model = getattr(sb3, args.algo)("MlpPolicy", env, seed=args.seed, verbose=1)
    model.learn(total_timesteps=args.steps)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    model.save(args.out)
    # One evaluation episode with the trained policy.
    obs, _ = env.reset(seed=args.seed + 1)
    total, done = 0.0, False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        total += reward
        done = terminated or truncated
    print(f"saved {args.out}; evaluation episode return {total:.2f} over {args.episode_cycles} cycles")
    return 0


if __name__ == "__main__":
    sys.exit(main())
