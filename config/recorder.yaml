# Parameters of the `recorder` node.
/**:
  ros__parameters:
    path: ""                   # bag directory (must not exist); "" = ./shear_cell_<UTC time>
    storage: mcap              # mcap | sqlite3
    topics: [""]               # [""] = every topic of msg_docs/topics.yaml
