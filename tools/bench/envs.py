"""The learning environment's throughput: steps per second of the paper scenario (2 agents, 10 Hz steps).

    python -m mavfleet.tools.bench.envs [--runs 3] [--steps 600]

- one process: FormationParallelEnv("paper") flown by slot_pull (envs.policies: a policy that costs nothing beside
  the fleet) for --steps steps after reset(), steps per wall second, median of --runs; beside it the same-run
  baseline, `mavfleet run paper` in lockstep (tools.formation_run.run_lockstep) flown by the same policy as its
  formation law (envs.policy_law), as agent periods (0.1 s of simulation) per wall second. Targets: at least 100
  steps/s on a core, and the environment's rate at least 1/1.2 of the run's (it adds at most 20 %).
- vectorised: the same in 2 processes at once (the host's 2 cores), their summed rate against twice the one-process
  rate measured in the same round. Target: at least 0.9 of linear.

The ratios are each round's, their median printed (a shared host's speed drifts between rounds).

Exits 1 when a target is missed.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import time

TARGET_STEPS_PER_S = 100.0
TARGET_OVERHEAD = 1.2
TARGET_SCALING = 0.9
PERIOD_S = 0.1  # the paper's agent period
POLICY_LAW = ['formation.law="mavfleet.envs.policy_law:PolicyLaw"',
              'policy.policy="mavfleet.envs.policies:slot_pull"']  # fmt: skip


def env_steps_per_s(steps: int, seed: int = 1) -> float:
    """Steps per wall second of one environment after its reset (the boot is not a step)."""
    from mavfleet.envs import FormationParallelEnv
    from mavfleet.envs.policies import slot_pull

    env = FormationParallelEnv("paper")
    obs, _ = env.reset(seed=seed)
    done = 0
    t = time.perf_counter()
    while env.agents and done < steps:
        obs, *_ = env.step({a: slot_pull(obs[a]) for a in env.agents})
        done += 1
    rate = done / (time.perf_counter() - t)
    env.close()
    return rate


def run_periods_per_s() -> float:
    """`mavfleet run paper` flown by the same policy as a formation law (envs.policy_law), in agent periods (0.1 s
    of simulation) per wall second: the same flight, through the daemon alone."""
    from mavfleet.tools.formation_run import run_lockstep
    from mavfleet.tools.scenario import bundled_scenarios, load_scenario

    scenario = load_scenario(bundled_scenarios()["paper"], POLICY_LAW)
    result = run_lockstep(scenario)
    return result.sim_s / PERIOD_S / result.wall_s


def _worker(steps: int, seed: int, out: mp.Queue) -> None:
    out.put(env_steps_per_s(steps, seed))


def vectorised(n: int, steps: int) -> float:
    """The summed steps per second of n environments, each in a process of its own, run at once."""
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(steps, k + 1, out)) for k in range(n)]
    for p in procs:
        p.start()
    rates = [out.get() for _ in procs]
    for p in procs:
        p.join()
    return sum(rates)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--steps", type=int, default=600, help="steps of each measured episode (60 s of the mission)")
    args = ap.parse_args(argv)
    single, run, vector = [], [], []
    for k in range(args.runs):
        single.append(env_steps_per_s(args.steps))
        run.append(run_periods_per_s())
        vector.append(vectorised(2, args.steps))
        print(f"  round {k + 1}: env {single[-1]:.0f} steps/s, run {run[-1]:.0f} periods/s, 2 envs in 2 processes "
              f"{vector[-1]:.0f} steps/s", flush=True)  # fmt: skip
    env, base, both = statistics.median(single), statistics.median(run), statistics.median(vector)
    # the ratios round by round, then their median: a round's figures are taken minutes apart at most
    overhead = statistics.median(b / e for b, e in zip(run, single, strict=True))
    scaling = statistics.median(v / (2 * e) for v, e in zip(vector, single, strict=True))
    checks = [("per core", env >= TARGET_STEPS_PER_S), ("overhead", overhead <= TARGET_OVERHEAD),
              ("scaling", scaling >= TARGET_SCALING)]  # fmt: skip
    print(f"paper, 2 agents at 10 Hz, median of {args.runs}: {env:.0f} env steps/s (target >= {TARGET_STEPS_PER_S:.0f}"
          f" {'met' if checks[0][1] else 'MISSED'}); mavfleet run in lockstep (baseline) {base:.0f} periods/s: the run"
          f" is {overhead:.2f}x the env (target <= {TARGET_OVERHEAD:.2f} {'met' if checks[1][1] else 'MISSED'}); 2 envs"
          f" in 2 processes {both:.0f} steps/s, {scaling:.2f} of linear (target >= {TARGET_SCALING:.2f} "
          f"{'met' if checks[2][1] else 'MISSED'})")  # fmt: skip
    return 0 if all(ok for _, ok in checks) else 1


if __name__ == "__main__":
    raise SystemExit(main())
