# python -m seqdeepipc.ui_check [out=docs/figures] [chromium=/usr/bin/chromium] [keep=DIR] [timeout=240] (make ui-check)
# The keys, their types and defaults: seqdeepipc.ui_check.UICheckConfig.
defaults:
  - ui_check_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.ui_check
    header: |-
      ${hydra.help.app_name}: open the printed MLflow UI links in a real headless Chromium on a tiny store (a
      sweep with eight child runs and its tables, a demo run) and screenshot them into out=: the runs-table
      link must show the runs table, the sweep link the parent run's comparison, the demo link the demo run.
      Needs the ui extra (pip install -e '.[ui]') and Debian's chromium. Exit status 1 when a link fails.
