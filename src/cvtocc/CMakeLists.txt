# Layers, bottom to top. A layer lists only the layers below it in DEPENDS, so an include that runs the wrong
# way fails to link. Later layers (data, synth, ops, models, losses, train, eval, infer, viz) join here.
add_subdirectory(core)
add_subdirectory(distributed)
add_subdirectory(geometry)
add_subdirectory(data)
add_subdirectory(synth)
add_subdirectory(ops)
add_subdirectory(models)
add_subdirectory(losses)
# `config` is the root of the typed configuration: it assembles the layers' config structs into the one
# ExperimentConfig that a YAML file in configs/ describes. It sits above every layer whose options it holds
# and below the layers that consume a whole experiment (train, eval, infer).
add_subdirectory(config)
add_subdirectory(parity)
add_subdirectory(train)
add_subdirectory(infer)
add_subdirectory(eval)
add_subdirectory(viz)
add_subdirectory(experiments)
