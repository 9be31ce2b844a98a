site_name: LOPAL toolkit
site_description: Learning from locally imperfect demonstrations - method, environments, baselines, studies
docs_dir: docs
strict: true
theme:
  name: mkdocs
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Method:
      - The method: method.md
      - Active data acquisition: teach.md
      - Paper fidelity: fidelity.md
      - "Fidelity: equation by equation": fidelity_equations.md
      - "Fidelity: measured effects": fidelity_effects.md
      - "Fidelity: every parameter on the benchmark": fidelity_benchmark.md
      - "Fidelity: candidate defaults": fidelity_candidates.md
  - Car:
      - lopal/CarTrack-v0: car.md
      - Physics, tracks, progress: car_model.md
      - Rewards: car_reward.md
      - Drivers and lopal-collect: car_driver.md
      - Pixel observations: car_pixels.md
  - Pipe:
      - lopal/PipeTrace-v0: pipe.md
      - Robot and controller: pipe_robot.md
      - Joint friction: pipe_friction.md
      - Simulated user: pipe_user.md
      - Contact and helpers: pipe_task.md
      - Window and mouse: pipe_window.md
  - Data and tools:
      - Shipped demonstrations: demos.md
      - Minari datasets: datasets.md
      - Videos: videos.md
      - Vector envs and stock SB3: sb3.md
      - Continuous quality: quality.md
  - Studies:
      - lopal-evaluate: evaluate.md
      - Outputs and statistics: leaderboard.md
      - lopal-teach outputs: teach_outputs.md
      - Teaching results: teach_results.md
      - Imperfection benchmark: imperfection.md
      - "Imperfection: results": imperfection_results.md
      - "Imperfection: normalisation": normalization.md
      - Experiments layer: experiments.md
      - Ray clusters: cluster.md
  - Baselines:
      - Overview: baselines.md
      - TLFSD: tlfsd.md
      - RLPD: rlpd.md
      - lopal-train-rlpd: rlpd_train.md
  - Figures:
      - Results: results.md
      - Benchmarks: benchmarks.md
      - "Benchmarks: RLPD": benchmarks_rlpd.md
  - Contributors:
      - Extending: extending.md
      - Internal interfaces: interfaces.md
  - API:
      - lopal: api/lopal.md
      - lopal_envs: api/lopal_envs.md
      - lopal_baselines: api/lopal_baselines.md
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: false
            show_root_toc_entry: false
            heading_level: 3
            members_order: source
            filters: ["!^_"]
