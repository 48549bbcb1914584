# The --help of every Hydra command of the package (select it with `override hydra/help: seqdeepipc`);
# a command's config sets hydra.help.app_name and hydra.help.header (what it does, its main keys).
app_name: ${hydra.job.name}
header: ${hydra.help.app_name}
# the config groups section; a command without groups of its own sets groups: ""
groups: |-
  == Config groups (group=option) ==
  $APP_CONFIG_GROUPS
footer: |-
  Set any key as key=value (nested: a.b=value), a config group as group=option.
  --cfg job prints the composed config, --hydra-help Hydra's own options; docs/configs.md has the rest.
template: |-
  ${hydra.help.header}

  ${hydra.help.groups}
  == Keys and their defaults ==
  $CONFIG
  ${hydra.help.footer}
