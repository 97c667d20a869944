# Relative paths are resolved against the directory cml-train was started from.
shared_data: ${oc.env:CML_SHARED_DATA,../shared/datasets}
data_dir: data
