# A run across containers: a Zenoh router, the learner, the discriminator and N actors.
#   deploy/build-image.sh
#   deploy/run.sh deploy/docker-compose.yml --scale actor=4
# run.sh starts the services detached, waits for the learner and returns its exit code: a
# container that dies does not end the run (`up --exit-code-from` would stop every container),
# and actors and the discriminator restart on failure (the learner drops a dead actor's
# incarnation when its lease ends, and books it). Every process is a Zenoh client of the router;
# results land in deploy/runs/$MAG_RUN (mounted at /runs). MAG_RUN (default compose) names the
# run and its folder; MAG_STEPS (default the config's 100000) sets the learner's steps.
version: "2.4"
services:
  router:
    image: mag:latest
    restart: on-failure
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
  learner:
    image: mag:latest
    depends_on: [router]
    volumes: ["./runs:/runs"]
    command: ["learner", "--run", "${MAG_RUN:-compose}", "--config", "/etc/mag/mag-scene1.toml",
              "--set", "steps=${MAG_STEPS:-100000}", "--out", "/runs/${MAG_RUN:-compose}",
              "--mode", "client", "--connect", "tcp/router:7447"]
  discriminator:
    image: mag:latest
    depends_on: [router]
    restart: on-failure
    volumes: ["./runs:/runs"]
    command: ["discriminator", "--run", "${MAG_RUN:-compose}", "--config", "/etc/mag/mag-scene1.toml",
              "--out", "/runs/${MAG_RUN:-compose}", "--mode", "client", "--connect", "tcp/router:7447"]
  actor:
    image: mag:latest
    depends_on: [router]
    restart: on-failure
    command: ["actor", "--run", "${MAG_RUN:-compose}", "--config", "/etc/mag/mag-scene1.toml",
              "--mode", "client", "--connect", "tcp/router:7447"]
