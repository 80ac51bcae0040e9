# A 3-robot beacon homing fleet as containers behind a Zenoh router (peers cannot find each other
# by multicast across container networks, so every process is a Zenoh client of the router).
# Logs and summaries go to the "runs" volume. Generated for robots.count = 3 in the config.
x-flexmlfd: &flexmlfd
  build: .
  image: flexmlfd:latest
  volumes: ["runs:/runs"]
  depends_on: [router]
  restart: "no"

services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    ports: ["7447:7447"]

  policy:
    <<: *flexmlfd
    command: ["policy-service", "configs/beacon_homing.toml", "--zenoh-mode", "client", "--zenoh-connect", "tcp/router:7447"]

  robot1:
    <<: *flexmlfd
    command: ["robot", "configs/beacon_homing.toml", "--id", "robot1", "--zenoh-mode", "client", "--zenoh-connect", "tcp/router:7447"]

  lci-robot1:
    <<: *flexmlfd
    command: ["lci", "configs/beacon_homing.toml", "--id", "robot1", "--out", "/runs/compose", "--zenoh-mode", "client", "--zenoh-connect", "tcp/router:7447"]
    restart: on-failure

  robot2:
    <<: *flexmlfd
    command: ["robot", "configs/beacon_homing.toml", "--id", "robot2", "--zenoh-mode", "client", "--zenoh-connect", "tcp/router:7447"]

  lci-robot2:
    <<: *flexmlfd
    command: ["lci", "configs/beacon_homing.toml", "--id", "robot2", "--out", "/runs/compose", "--zenoh-mode", "client", "--zenoh-connect", "tcp/router:7447"]
    restart: on-failure

  robot3:
    <<: *flexmlfd
    command: ["robot", "configs/beacon_homing.toml", "--id", "robot3", "--zenoh-mode", "client", "--zenoh-connect", "tcp/router:7447"]

  lci-robot3:
    <<: *flexmlfd
    command: ["lci", "configs/beacon_homing.toml", "--id", "robot3", "--out", "/runs/compose", "--zenoh-mode", "client", "--zenoh-connect", "tcp/router:7447"]
    restart: on-failure

  teacher:
    <<: *flexmlfd
    command: ["teacher", "configs/beacon_homing.toml", "--id", "sim", "--out", "/runs/compose", "--zenoh-mode", "client", "--zenoh-connect", "tcp/router:7447"]

  clock:
    <<: *flexmlfd
    command: ["clock", "configs/beacon_homing.toml", "--out", "/runs/compose", "--zenoh-mode", "client", "--zenoh-connect", "tcp/router:7447"]

volumes:
  runs: {}
