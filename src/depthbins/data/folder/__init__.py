"""Your own footage (``data=folder``): a folder of image sequences with one intrinsics file each
(:mod:`.layout`, :mod:`.intrinsics`), its triplets (:mod:`.dataset`), the DataModule
(:mod:`.datamodule`) and ``depthbins-prepare-video`` (:mod:`.video`)."""
