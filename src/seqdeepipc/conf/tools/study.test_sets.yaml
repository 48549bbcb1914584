# python -m seqdeepipc.study.test_sets sweep_dir=DIR sets.NAME=ROOT[@PROBE] [sets.NAME=ROOT ...] [seq=1,3]
#     [metrics=a,b] [reference=NAME] [n_perm=N]   (make study-test-sets)
# The keys, their types and defaults: seqdeepipc.study.test_sets.EvalSetsConfig.
defaults:
  - study.test_sets_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.study.test_sets
    header: |-
      ${hydra.help.app_name}: test every finished cell of a sweep (sweep_dir=) on other test sets
      (sets.NAME=ROOT, or ROOT@blank_camera for the camera inputs blanked; the first is the reference), then
      per model and set the second K of seq=LOW,HIGH against the first, and each set against the reference:
      the mean difference over the frames both have and a paired sign-flip test over the routes. Writes
      <sweep_dir>/test_sets.md, .csv, .png and test_sets_vs_<reference>.csv.
