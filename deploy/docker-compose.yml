# A run across containers: a Zenoh router, the learner, the discriminator and N actors.
#   deploy/build-image.sh
#   docker-compose -f deploy/docker-compose.yml up --scale actor=4 --exit-code-from learner
# Every process is a Zenoh client of the router; results land in deploy/runs/ (mounted at /runs).
# Processes told to stop leave after the learner, so the learner's container exits first and the
# command returns with the learner's exit code (--exit-code-from then stops the router).
version: "2.4"
services:
  router:
    image: mag:latest
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
  learner:
    image: mag:latest
    depends_on: [router]
    volumes: ["./runs:/runs"]
    command: ["learner", "--run", "compose", "--config", "/etc/mag/mag-scene1.toml", "--out", "/runs/compose",
              "--mode", "client", "--connect", "tcp/router:7447"]
  discriminator:
    image: mag:latest
    depends_on: [router]
    volumes: ["./runs:/runs"]
    command: ["discriminator", "--run", "compose", "--config", "/etc/mag/mag-scene1.toml", "--out", "/runs/compose",
              "--mode", "client", "--connect", "tcp/router:7447"]
  actor:
    image: mag:latest
    depends_on: [router]
    command: ["actor", "--run", "compose", "--config", "/etc/mag/mag-scene1.toml",
              "--mode", "client", "--connect", "tcp/router:7447"]
