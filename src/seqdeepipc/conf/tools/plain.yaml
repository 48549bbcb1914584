# @package _global_
# The Hydra settings of a command that writes no run folder of its own (a typed command's YAML lists it
# after its schema): no .hydra/ folder, no <command>.log, Python's logging left as it is (warnings on
# stderr), the working directory kept. `--help` is the package's one help template.
defaults:
  - override /hydra/help: seqdeepipc
  - override /hydra/job_logging: none
  - override /hydra/hydra_logging: none

hydra:
  output_subdir: null
  run:
    dir: .
  job:
    chdir: false
  help:
    groups: ""
