# Parameters of the `recorder` node.
/**:
  ros__parameters:
    path: ""                   # bag directory (must not exist); "" = ./shear_cell_<UTC time>
    storage: mcap              # mcap | sqlite3
    compression: auto          # auto (zstd for mcap, none for sqlite3) | zstd | lz4 | none
    flush_period: 0.5          # s of wall time: a SIGKILL of the recorder loses at most about this much
    topics: [""]               # [""] = every topic of msg_docs/topics.yaml
    batch: 300                 # messages per bulk write
    write_period: 0.02         # s of wall time: a smaller buffer is written at least this often
    process_period: 0.005      # s of wall time between polls / bulk writes of the buffer
    poll: true                 # take the 1 kHz topics in batches, not by per-message callbacks
