version: 1
description: generated from ground truth by `actfovea expectations`
logs:
- log: sim_clean.mcap
  description: 'clean run (ground truth: none)'
  clean: true
  max_false_alarm_steps: 0
  golden:
    report: golden/sim_clean.report.json
    steps: golden/sim_clean.steps.parquet
    abs_tolerance: 1.0e-09
    rel_tolerance: 1.0e-06
    ignore: [tool.version]
- log: sim_delay_honest
  description: 'ground truth: delay:end=none,frames=3,onset=0,stamps=honest'
  findings:
  - type: delay
    onset_steps: [0, 10]
  forbidden: [overlay, freeze, drift]
  max_false_alarm_steps: 0
  golden:
    report: golden/sim_delay_honest.report.json
    steps: golden/sim_delay_honest.steps.parquet
    abs_tolerance: 1.0e-09
    rel_tolerance: 1.0e-06
    ignore: [tool.version]
- log: sim_delay_restamped.mcap
  description: 'ground truth: delay:end=none,frames=3,onset=0,stamps=restamped'
  findings:
  - type: delay
    onset_steps: [0, 10]
  forbidden: [overlay, freeze, drift]
  max_false_alarm_steps: 0
  golden:
    report: golden/sim_delay_restamped.report.json
    steps: golden/sim_delay_restamped.steps.parquet
    abs_tolerance: 1.0e-09
    rel_tolerance: 1.0e-06
    ignore: [tool.version]
- log: sim_drift.mcap
  description: 'ground truth: drift:direction=none,end=none,magnitude=0.3,onset=10,phase=approach,ramp=10,seed=0'
  findings:
  - type: drift
    onset_steps: [7, 20]
  forbidden: [overlay, delay, freeze]
  max_false_alarm_steps: 0
  golden:
    report: golden/sim_drift.report.json
    steps: golden/sim_drift.steps.parquet
    abs_tolerance: 1.0e-09
    rel_tolerance: 1.0e-06
    ignore: [tool.version]
- log: sim_freeze.bag
  description: 'ground truth: freeze:onset=30,reencode=true,stamps=restamped'
  findings:
  - type: freeze
    onset_steps: [27, 40]
  forbidden: [overlay, delay, drift]
  max_false_alarm_steps: 0
  golden:
    report: golden/sim_freeze.report.json
    steps: golden/sim_freeze.steps.parquet
    abs_tolerance: 1.0e-09
    rel_tolerance: 1.0e-06
    ignore: [tool.version]
- log: sim_overlay.mcap
  description: 'ground truth: overlay:alpha=0.6,cell=8,end=none,onset=15,pattern=checker,seed=0,size=0.3,size_px=none,x=0.5,y=0.5'
  findings:
  - type: overlay
    onset_steps: [12, 25]
  forbidden: [delay, freeze, drift]
  max_false_alarm_steps: 0
  golden:
    report: golden/sim_overlay.report.json
    steps: golden/sim_overlay.steps.parquet
    abs_tolerance: 1.0e-09
    rel_tolerance: 1.0e-06
    ignore: [tool.version]
- log: sim_pause.mcap
  description: 'clean run (ground truth: none)'
  clean: true
  max_false_alarm_steps: 0
  golden:
    report: golden/sim_pause.report.json
    steps: golden/sim_pause.steps.parquet
    abs_tolerance: 1.0e-09
    rel_tolerance: 1.0e-06
    ignore: [tool.version]
- log: scripted_reach.mcap
  description: 'scripted reach, clean by construction (no ground truth record: written by hand)'
  clean: true
  max_false_alarm_steps: 0
