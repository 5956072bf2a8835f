# Pipeline config of this project (DESIGN.md §5; "Running the pipeline" in the package README).
# Written by `pipeline init`. The project folder is the one holding configs/: sessions are
# folders raw/<session>/ with a session.yaml (raw/README.md); `pipeline run` writes processed/
# and reports/ next to them. Any command finds the project from a working directory at or
# below it, or takes `pipeline --project DIR <command>`.
#
# The datasets below calibrate the simulated recordings: `pipeline simulate --small` (a few
# seconds; without --small the full default set) writes them into raw/, then `pipeline run`.
# For your own recordings, copy each session into raw/<name>/, check it with
# `pipeline check <name>`, and replace the datasets by your own, e.g.
#
#   robot: panda
#   datasets:
#     lab:
#       method: mocap              # mocap | closed_chain | geometric | pso | closed_chain_nominal_mean
#       sessions: [rsa_0601]       # folders in raw/
#       prior: {length: 5.0e-4, angle: 8.7e-4}   # optional (closed_chain / mocap): 1 sigma, m and rad
#   validation: [grid_0601]        # sessions or datasets every model is scored on
#
# `robot:` is a name in this project's configs/robots/ (your own robot YAMLs, which shadow the
# packaged ones of the same name), a packaged robot (`pipeline robots` validates, lists and
# exports every robot the project sees), or a path to a robot YAML / model.yaml.
