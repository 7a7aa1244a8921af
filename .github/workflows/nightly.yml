# Nightly regression gate for a user's CI: plays libero_goal on the embedded default (scripted
# reference policy + scene planner) and gates it against the committed recorded baseline of its
# configuration (baselines/recorded/scripted__scene__none+cleaned__libero_goal__<config hash>.json).
# The job fails on a significant regression (exact McNemar on paired cases, Holm-corrected,
# minimum effect 5 points), on an error rate above 2%, and - --strict - on any flipped episode:
# every reset is seeded from its case, so a deterministic policy replays each case exactly.
# --sequential plays each mode's comparison with its baseline (and with none) in the sequential
# paired test's seeded stratified order and stops it once decided: "differs (B worse)" by at least
# the minimum effect fails, "no difference above 0.1" passes (an identical replay decides it after
# 44 of 50 pairs per mode), so fewer episodes are played when decided; the cases left are reported
# as skipped with the decision, never as passed, and --strict gates the flips among the cases
# played (docs/sequential.md, "pytest bench --gate --sequential").
# To gate a VLA instead, change --policy/--planner and commit that configuration's baseline first
# (a missing baseline is written by the first gated run, which fails on purpose); a stochastic
# policy drops --strict.
name: nightly-gate

on:
  schedule:
    - cron: "17 3 * * *"  # 03:17 UTC every night
  workflow_dispatch: {}

jobs:
  gate:
    runs-on: ubuntu-latest
    timeout-minutes: 60
    env:
      MUJOCO_GL: egl
      OMP_NUM_THREADS: "1"
      MKL_NUM_THREADS: "1"
      OPENBLAS_NUM_THREADS: "1"
      # the lock pins torch==2.13.0 (used by the hf planner and the tests, not by the bench);
      # PyTorch's CPU index keeps pip from pulling the multi-GB CUDA build
      PIP_EXTRA_INDEX_URL: https://download.pytorch.org/whl/cpu
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: System libraries for headless MuJoCo (EGL on Mesa)
        run: sudo apt-get update && sudo apt-get install -y libegl1 libgl1 libosmesa6
      - name: Set up the environment (pinned requirements)
        run: make setup
      - name: Play libero_goal and gate it
        run: >
          .venv/bin/pytest bench -k libero_goal -n 2 --gate --strict --sequential
          --run-id nightly-${{ github.run_id }}
      - name: Report
        if: always()
        run: .venv/bin/bridgelang report reports/nightly-${{ github.run_id }}
      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: nightly-report-${{ github.run_id }}
          path: |
            reports/nightly-${{ github.run_id }}/
