# A design sweep on every pull request that touches a system file, split over N = 3 jobs.
#
# Copy this file to .github/workflows/sweep.yml in the repository that holds your system
# files and set the two variables below (IDAPBC, SYSTEM). Each shard job sweeps the points with
# index % 3 == shard; the merge job joins them in index order, fails when any point does not
# pass, and writes the report to the run's summary page.
name: idapbc sweep

on:
  pull_request:
    paths: ["systems/**"]
  workflow_dispatch:

permissions:
  contents: read

env:
  # What pip installs for idapbc: a version from your index, a git URL or a path.
  IDAPBC: idapbc
  # The design under review.
  SYSTEM: systems/cable_robot.yaml

jobs:
  shard:
    name: sweep shard ${{ matrix.shard }}
    runs-on: ubuntu-latest
    strategy:
      fail-fast: false
      matrix:
        # N = 3 jobs; the N in --shard below is strategy.job-total, so changing this list is enough.
        shard: [0, 1, 2]
    steps:
      - uses: actions/checkout@v6
      - uses: actions/setup-python@v6
        with:
          python-version: "3.12"
      - name: Install idapbc
        run: python -m pip install "$IDAPBC"
      - name: Sweep this shard
        run: >-
          idapbc sweep "$SYSTEM"
          --grid k1=0.1:1000:9:log --grid k2=0.1:1000:9:log --linearize
          --shard ${{ matrix.shard }}/${{ strategy.job-total }} -o shard.csv
      # the CSV and its sidecar (the shard's identity and sha256, which merge checks)
      - uses: actions/upload-artifact@v6
        with:
          name: shard-${{ matrix.shard }}
          path: |
            shard.csv
            shard.csv.meta.json
          if-no-files-found: error

  merge:
    name: merge and require pass
    needs: shard
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v6
      - uses: actions/setup-python@v6
        with:
          python-version: "3.12"
      - name: Install idapbc
        run: python -m pip install "$IDAPBC"
      - uses: actions/download-artifact@v7
        with:
          pattern: shard-*
          path: shards
      - name: Merge the shards; fail when any point does not pass
        run: idapbc merge shards/shard-*/shard.csv -o sweep.csv --require pass
      - name: Report to the summary page
        if: always()
        run: idapbc report "$SYSTEM" --github --no-plots
      - uses: actions/upload-artifact@v6
        if: always()
        with:
          name: sweep
          path: |
            sweep.csv
            sweep.csv.meta.json
          if-no-files-found: ignore
