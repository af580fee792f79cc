"""The choices of `dexemg import emg2pose`, in a module the command line loads without h5py."""

TIME_SOURCES = ("auto", "attribute", "column")  # where the sample clock comes from
DEFAULT_LABEL_RATE_HZ = 100.0  # rate of the written joint labels
