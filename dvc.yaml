stages:
  cpc_dataset:
    cmd: >-
      papermill notebooks/01_cpc_dataset.ipynb results/notebooks/01_cpc_dataset.ipynb -k python3
      -p params_path params.yaml -p data_dir data/cpc_dataset -p results_dir results
    deps:
      - notebooks/01_cpc_dataset.ipynb
      - src/paperlib/config.py
      - src/paperlib/dataset
      - src/paperlib/planning/__init__.py
      - src/paperlib/planning/multiphase.py
      - src/paperlib/planning/problem.py
      - src/paperlib/planning/trajectory.py
      - src/paperlib/planning/transcription.py
      - src/paperlib/policy/__init__.py
      - src/paperlib/policy/layout.py
      - src/paperlib/quad.py
      - src/paperlib/sim.py
    params:
      - seed
      - d_tol_m
      - vehicle
      - box
      - planner
      - sim.dt_s
      - sim.control_period_s
      - sim.rate_gain_per_s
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
  train:
    cmd: >-
      papermill notebooks/02_train.ipynb results/notebooks/02_train.ipynb -k python3
      -p params_path params.yaml -p pairs_dir data/cpc_dataset/pairs -p model_dir models_bc
      -p results_dir results
    deps:
      - notebooks/02_train.ipynb
      - data/cpc_dataset
      - src/paperlib/config.py
      - src/paperlib/dataset/headings.py
      - src/paperlib/dataset/pairs.py
      - src/paperlib/dataset/store.py
      - src/paperlib/dataset/tasks.py
      - src/paperlib/planning/__init__.py
      - src/paperlib/planning/problem.py
      - src/paperlib/planning/trajectory.py
      - src/paperlib/policy
      - src/paperlib/quad.py
      - src/paperlib/sim.py
    params:
      - seed
      - train
      - dataset.delay_s
      - sim.control_period_s
    outs:
      - models_bc
      - results/notebooks/02_train.ipynb:
          cache: false
      - results/tables/train_history.csv:
          cache: false
    metrics:
      - results/metrics/train.json:
          cache: false
    plots:
      - results/figures/train_loss.png:
          cache: false
  dagger:
    cmd: >-
      papermill notebooks/03_dagger.ipynb results/notebooks/03_dagger.ipynb -k python3
      -p params_path params.yaml -p data_dir data/cpc_dataset -p bc_dir models_bc
      -p model_dir models -p work_dir data/dagger -p results_dir results
    deps:
      - notebooks/03_dagger.ipynb
      - models_bc
      - data/cpc_dataset
      - src/paperlib/config.py
      - src/paperlib/control/hold.py
      - src/paperlib/control/recovery.py
      - src/paperlib/control/tracking.py
      - src/paperlib/control/wncnet.py
      - src/paperlib/dagger
      - src/paperlib/dataset/__init__.py
      - src/paperlib/dataset/generate.py
      - src/paperlib/dataset/headings.py
      - src/paperlib/dataset/pairs.py
      - src/paperlib/dataset/store.py
      - src/paperlib/dataset/tasks.py
      - src/paperlib/evaluation/metrics.py
      - src/paperlib/minco/flatness.py
      - src/paperlib/minco/minco.py
      - src/paperlib/planning/__init__.py
      - src/paperlib/planning/multiphase.py
      - src/paperlib/planning/problem.py
      - src/paperlib/planning/trajectory.py
      - src/paperlib/planning/transcription.py
      - src/paperlib/policy
      - src/paperlib/quad.py
      - src/paperlib/sim.py
    params:
      - seed
      - d_tol_m
      - vehicle
      - box
      - planner
      - sim
      - dataset
      - train
      - dagger
      - sim_compare.success_wp1_radius_m
    outs:
      - models
      - data/dagger:
          persist: true  # resume: a round's finished plans (same fingerprint) are kept
      - results/notebooks/03_dagger.ipynb:
          cache: false
      - results/tables/dagger_rounds.csv:
          cache: false
      - results/tables/dagger_history.csv:
          cache: false
    metrics:
      - results/metrics/dagger.json:
          cache: false
    plots:
      - results/figures/dagger.png:
          cache: false
  sim_compare:
    cmd: >-
      papermill notebooks/04_sim_compare.ipynb results/notebooks/04_sim_compare.ipynb -k python3
      -p params_path params.yaml -p bench_dir data/sim_compare -p model_dir models
      -p results_dir results
    deps:
      - notebooks/04_sim_compare.ipynb
      - models
      - src/paperlib/config.py
      - src/paperlib/control/hold.py
      - src/paperlib/control/recovery.py
      - src/paperlib/control/tracking.py
      - src/paperlib/control/wncnet.py
      - src/paperlib/dataset/__init__.py
      - src/paperlib/dataset/generate.py
      - src/paperlib/dataset/headings.py
      - src/paperlib/dataset/pairs.py
      - src/paperlib/dataset/store.py
      - src/paperlib/dataset/tasks.py
      - src/paperlib/evaluation/metrics.py
      - src/paperlib/evaluation/sim_compare.py
      - src/paperlib/evaluation/tracks.py
      - src/paperlib/minco/flatness.py
      - src/paperlib/minco/minco.py
      - src/paperlib/planning/__init__.py
      - src/paperlib/planning/multiphase.py
      - src/paperlib/planning/problem.py
      - src/paperlib/planning/trajectory.py
      - src/paperlib/planning/transcription.py
      - src/paperlib/policy
      - src/paperlib/quad.py
      - src/paperlib/sim.py
    params:
      - seed
      - d_tol_m
      - vehicle
      - box
      - planner
      - sim
      - dataset
      - sim_compare
      - tracking
      - hold
    outs:
      - data/sim_compare:
          persist: true  # resume: planned shards that verify are kept
      - results/notebooks/04_sim_compare.ipynb:
          cache: false
      - results/tables/sim_compare.md:
          cache: false
      - results/tables/sim_compare.csv:
          cache: false
      - results/tables/sim_compare_tasks.csv:
          cache: false
    metrics:
      - results/metrics/sim_compare.json:
          cache: false
    plots:
      - results/figures/sim_compare.png:
          cache: false
  delay_sweep:
    cmd: >-
      papermill notebooks/05_delay_sweep.ipynb results/notebooks/05_delay_sweep.ipynb -k python3
      -p params_path params.yaml -p model_dir models -p results_dir results
    deps:
      - notebooks/05_delay_sweep.ipynb
      - models
      - src/paperlib/config.py
      - src/paperlib/control/hold.py
      - src/paperlib/control/recovery.py
      - src/paperlib/control/tracking.py
      - src/paperlib/control/wncnet.py
      - src/paperlib/dataset/__init__.py
      - src/paperlib/dataset/generate.py
      - src/paperlib/dataset/headings.py
      - src/paperlib/dataset/pairs.py
      - src/paperlib/dataset/store.py
      - src/paperlib/dataset/tasks.py
      - src/paperlib/evaluation/metrics.py
      - src/paperlib/evaluation/sim_compare.py
      - src/paperlib/evaluation/tracks.py
      - src/paperlib/minco/flatness.py
      - src/paperlib/minco/minco.py
      - src/paperlib/planning/__init__.py
      - src/paperlib/planning/multiphase.py
      - src/paperlib/planning/problem.py
      - src/paperlib/planning/trajectory.py
      - src/paperlib/planning/transcription.py
      - src/paperlib/policy
      - src/paperlib/quad.py
      - src/paperlib/sim.py
    params:
      - d_tol_m
      - vehicle
      - planner
      - sim
      - delay_sweep
      - tracking
      - hold
    outs:
      - results/notebooks/05_delay_sweep.ipynb:
          cache: false
      - results/tables/delay_sweep.md:
          cache: false
      - results/tables/delay_sweep.csv:
          cache: false
    metrics:
      - results/metrics/delay_sweep.json:
          cache: false
    plots:
      - results/figures/delay_sweep.png:
          cache: false
  multi_waypoint:
    cmd: >-
      papermill notebooks/06_multi_waypoint.ipynb results/notebooks/06_multi_waypoint.ipynb -k python3
      -p params_path params.yaml -p model_dir models -p results_dir results
    deps:
      - notebooks/06_multi_waypoint.ipynb
      - models
      - src/paperlib/config.py
      - src/paperlib/control/hold.py
      - src/paperlib/control/recovery.py
      - src/paperlib/control/moving.py
      - src/paperlib/control/tracking.py
      - src/paperlib/control/transition.py
      - src/paperlib/control/wncnet.py
      - src/paperlib/evaluation/metrics.py
      - src/paperlib/evaluation/multi_waypoint.py
      - src/paperlib/evaluation/tracks.py
      - src/paperlib/minco
      - src/paperlib/planning
      - src/paperlib/policy
      - src/paperlib/quad.py
      - src/paperlib/sim.py
    params:
      - d_tol_m
      - vehicle
      - planner
      - sim
      - minco
      - tracking
      - hold
      - transition
      - multi_waypoint
    outs:
      - results/notebooks/06_multi_waypoint.ipynb:
          cache: false
      - results/tables/multi_waypoint.md:
          cache: false
      - results/tables/multi_waypoint.csv:
          cache: false
      - results/tables/multi_waypoint_moving.csv:
          cache: false
    metrics:
      - results/metrics/multi_waypoint.json:
          cache: false
    plots:
      - results/figures/multi_waypoint.png:
          cache: false
  heading:
    cmd: >-
      papermill notebooks/07_heading.ipynb results/notebooks/07_heading.ipynb -k python3
      -p params_path params.yaml -p heading_dir data/heading -p results_dir results
      -p free_pairs_dir data/cpc_dataset/pairs -p free_dagger_dir data/dagger
    deps:
      - notebooks/07_heading.ipynb
      - data/cpc_dataset/pairs
      - data/dagger
      - src/paperlib/config.py
      - src/paperlib/control/hold.py
      - src/paperlib/control/recovery.py
      - src/paperlib/control/tracking.py
      - src/paperlib/control/wncnet.py
      - src/paperlib/dagger/relabel.py
      - src/paperlib/dagger/stage.py
      - src/paperlib/dataset/__init__.py
      - src/paperlib/dataset/generate.py
      - src/paperlib/dataset/headings.py
      - src/paperlib/dataset/pairs.py
      - src/paperlib/dataset/store.py
      - src/paperlib/dataset/tasks.py
      - src/paperlib/evaluation/heading.py
      - src/paperlib/evaluation/metrics.py
      - src/paperlib/minco/flatness.py
      - src/paperlib/minco/minco.py
      - src/paperlib/planning/__init__.py
      - src/paperlib/planning/multiphase.py
      - src/paperlib/planning/problem.py
      - src/paperlib/planning/trajectory.py
      - src/paperlib/planning/transcription.py
      - src/paperlib/policy
      - src/paperlib/quad.py
      - src/paperlib/sim.py
    params:
      - seed
      - d_tol_m
      - vehicle
      - box
      - planner
      - sim
      - dataset
      - train
      - tracking
      - hold
      - dagger
      - heading
    outs:
      - data/heading:
          persist: true  # resume: finished dataset and benchmark shards that verify are kept
      - results/notebooks/07_heading.ipynb:
          cache: false
      - results/tables/heading.md:
          cache: false
      - results/tables/heading.csv:
          cache: false
      - results/tables/heading_tasks.csv:
          cache: false
      - results/tables/heading_train_history.csv:
          cache: false
      - results/tables/heading_dagger_rounds.csv:
          cache: false
      - results/tables/heading_dagger_history.csv:
          cache: false
    metrics:
      - results/metrics/heading.json:
          cache: false
      - results/metrics/heading_train.json:
          cache: false
      - results/metrics/heading_dagger.json:
          cache: false
    plots:
      - results/figures/heading.png:
          cache: false
      - results/figures/heading_train_loss.png:
          cache: false
      - results/figures/heading_dagger.png:
          cache: false
