# An example sweep (docs/sweeps.md): `serow-lcd sweep example --out out/sweep` (or a copy of this file).
# Three simulated 10 s TALOS walks over mixed friction, both estimators, four contact sources and three
# parameter settings: 72 runs. Run it again and nothing reruns; kill it and it resumes.
name: example
robot: talos                        # robot config name or path (one robot per spec)
# logs: [logs/*.bag, /data/lab/**/*.mcap]   # paths or globs (relative to this file); with or instead of simulate
simulate:                           # simulated logs (written to OUT/sims/), run like the logs above
  scenarios: [mixed-friction]
  seeds: [1, 2, 3]
  duration_s: 10
estimators: [ekf, graph]
contacts: [lcd, schmitt, threshold, truth]
models: [lcd-atlas]                 # LCD models for the contacts lcd / lcd-reduced
weightings: [prob]
params:                             # each setting: NoiseParams fields (SI units in the names) and estimator options
  list:
    - {name: default}
    - {name: stiff-contact, contact_position_rw_m_sqrt_s: 0.002}
    - {name: loose-contact, contact_position_rw_m_sqrt_s: 0.008, p_min: 0.01}
  # or a grid (every combination), e.g.
  # grid: {contact_position_rw_m_sqrt_s: [0.002, 0.004, 0.008], gate: [0.99, 0.999, off]}
