stages:
  cpc_dataset:
    cmd: >-
      papermill notebooks/01_cpc_dataset.ipynb results/notebooks/01_cpc_dataset.ipynb -k python3
      -p params_path params.yaml -p data_dir data/cpc_dataset -p results_dir results
    deps:
      - notebooks/01_cpc_dataset.ipynb
      - src/paperlib/dataset
      - src/paperlib/planning
      - src/paperlib/quad.py
      - src/paperlib/config.py
    params:
      - seed
      - d_tol_m
      - vehicle
      - box
      - planner
      - sim.control_period_s
      - dataset
    outs:
      - data/cpc_dataset:
          persist: true  # resume: finished shards that verify (same fingerprint) are kept
      - results/notebooks/01_cpc_dataset.ipynb:
          cache: false
      - results/tables/cpc_dataset_solver.md:
          cache: false
      - results/tables/cpc_dataset_solver.csv:
          cache: false
    metrics:
      - results/metrics/cpc_dataset.json:
          cache: false
    plots:
      - results/figures/cpc_dataset.png:
          cache: false
