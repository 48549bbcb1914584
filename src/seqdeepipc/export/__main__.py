"""The export command: ``python -m seqdeepipc.export ckpt_path=... [format=...] [out_dir=...]``."""

from seqdeepipc.export.command import main

if __name__ == "__main__":
    main()
