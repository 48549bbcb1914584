# python -m seqdeepipc.nets.convert src=IN.pth dst=OUT.pt layout=seq_deepipc_rb15 [to_authors=true]
# The keys, their types and defaults: seqdeepipc.nets.convert.ConvertConfig.
defaults:
  - nets.convert_schema
  - plain
  - _self_

hydra:
  help:
    app_name: python -m seqdeepipc.nets.convert
    header: |-
      ${hydra.help.app_name}: convert an authors' state dict (src=, a .pth their torch.save(model.state_dict())
      wrote) into a seqdeepipc net file (dst=), strictly: a key that does not fit is an error naming the
      file, and the layouts its keys do fit. to_authors=true converts one of our net files back.

      Keys: src=FILE dst=FILE layout=NAME (a layout of nets/convert.py; a wrong one lists them) to_authors=true.
