# python -m seqdeepipc.compare.ui_links [tracking_uri=URI] [ui=URL] [port=5000] [experiment=NAME] (make ui)
# The keys, their types and defaults: seqdeepipc.compare.ui_links.LinksConfig.
defaults:
  - compare.ui_links_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.compare.ui_links
    header: |-
      ${hydra.help.app_name}: direct links into the MLflow UI that open on the runs, not on MLflow 3's GenAI
      pages: the experiment's runs table, the newest sweep's parent run and the newest demo run.
