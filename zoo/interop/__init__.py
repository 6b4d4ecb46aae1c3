"""Meeting other projects' files: foreign checkpoints (:mod:`zoo.interop.foreign`) and real
camera frames (:mod:`zoo.interop.camera`)."""
