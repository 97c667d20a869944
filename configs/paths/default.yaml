# The shared real-data samples: $CML_SHARED_DATA, else shared/datasets beside the cml checkout (the same folder from
# any working directory). Override for one command with paths.shared_data=/path/to/datasets.
shared_data: ${cml.shared_data:}
# Data rendered by cml-synth, relative to the directory the command runs in (like outputs/).
data_dir: data
# The CPU model the project ships (cml/models/weights/, see docs/model_card.md).
shipped_model: ${cml.shipped_model:}
