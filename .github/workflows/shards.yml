# The whole benchmark as a CI matrix: N shards play in parallel jobs (`pytest bench --shard i/N`,
# balanced by task), then one job merges them (`bridgelang merge`, refused on mixed configurations
# or conflicting outcomes), reports and gates the merged run. On a cluster, `bridgelang launch
# --executor slurm --shards N -- <bench options>` does the same with a Slurm job array.
name: bench-shards

on:
  workflow_dispatch:
    inputs:
      bench_args:
        description: "pytest bench options"
        default: "--modes none --episodes 50"

env:
  MUJOCO_GL: egl
  OMP_NUM_THREADS: "1"
  MKL_NUM_THREADS: "1"
  OPENBLAS_NUM_THREADS: "1"
  PIP_EXTRA_INDEX_URL: https://download.pytorch.org/whl/cpu  # the lock's torch==2.13.0 as its CPU build

jobs:
  shard:
    runs-on: ubuntu-latest
    timeout-minutes: 240
    strategy:
      fail-fast: false
      matrix:
        shard: [0, 1, 2, 3]
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - run: sudo apt-get update && sudo apt-get install -y libegl1 libgl1 libosmesa6
      - run: make setup
      - name: Play shard ${{ matrix.shard }} of 4
        run: >
          .venv/bin/pytest bench -n 2 ${{ inputs.bench_args }}
          --shard ${{ matrix.shard }}/4 --run-id shard-${{ matrix.shard }}
      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: shard-${{ matrix.shard }}
          path: reports/shard-${{ matrix.shard }}/

  merge:
    needs: shard
    if: always()
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - run: make setup
      - uses: actions/download-artifact@v4
        with:
          path: shards/
      - run: .venv/bin/bridgelang merge shards/shard-* --out reports/merged
      - run: .venv/bin/bridgelang report reports/merged
      - run: .venv/bin/bridgelang gate reports/merged --strict
      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: merged
          path: reports/merged/
