# The run of docker-compose.yml, secure: every process joins the router over QUIC (TLS 1.3) with
# its own certificate and password, the router enforces each one's access rules, and each
# container mounts only its own folder of the run's (read-only at /certs): no container holds
# the authority's key or another's secret, and actor i may put only on actor i's keys.
#   deploy/build-image.sh
#   target/release/mag certs --out deploy/certs --hosts router --actors 4   # "router": the name clients connect to
#   deploy/run.sh deploy/docker-compose.secure.yml
# Four actors, one service each (a replica of one service would share one identity): for more,
# make more with `--actors N` and add services actor-4, ... as below. Results land in
# deploy/runs/$MAG_RUN (default compose-secure); MAG_STEPS sets the learner's steps.
version: "2.4"
x-actor: &actor
  image: mag:latest
  depends_on: [router]
  restart: on-failure
services:
  router:
    image: mag:latest
    restart: on-failure
    volumes: ["./certs/router:/certs:ro"]
    command: ["router", "--listen", "quic/0.0.0.0:7447", "--secure", "/certs"]
  learner:
    image: mag:latest
    depends_on: [router]
    volumes: ["./runs:/runs", "./certs/learner:/certs:ro"]
    command: ["learner", "--run", "${MAG_RUN:-compose-secure}", "--config", "/etc/mag/mag-scene1.toml",
              "--set", "steps=${MAG_STEPS:-100000}", "--out", "/runs/${MAG_RUN:-compose-secure}",
              "--connect", "quic/router:7447", "--secure", "/certs"]
  discriminator:
    image: mag:latest
    depends_on: [router]
    restart: on-failure
    volumes: ["./runs:/runs", "./certs/discriminator:/certs:ro"]
    command: ["discriminator", "--run", "${MAG_RUN:-compose-secure}", "--config", "/etc/mag/mag-scene1.toml",
              "--out", "/runs/${MAG_RUN:-compose-secure}", "--connect", "quic/router:7447", "--secure", "/certs"]
  actor-0:
    <<: *actor
    volumes: ["./certs/actor-0:/certs:ro"]
    command: ["actor", "--id", "0", "--run", "${MAG_RUN:-compose-secure}", "--config", "/etc/mag/mag-scene1.toml",
              "--connect", "quic/router:7447", "--secure", "/certs"]
  actor-1:
    <<: *actor
    volumes: ["./certs/actor-1:/certs:ro"]
    command: ["actor", "--id", "1", "--run", "${MAG_RUN:-compose-secure}", "--config", "/etc/mag/mag-scene1.toml",
              "--connect", "quic/router:7447", "--secure", "/certs"]
  actor-2:
    <<: *actor
    volumes: ["./certs/actor-2:/certs:ro"]
    command: ["actor", "--id", "2", "--run", "${MAG_RUN:-compose-secure}", "--config", "/etc/mag/mag-scene1.toml",
              "--connect", "quic/router:7447", "--secure", "/certs"]
  actor-3:
    <<: *actor
    volumes: ["./certs/actor-3:/certs:ro"]
    command: ["actor", "--id", "3", "--run", "${MAG_RUN:-compose-secure}", "--config", "/etc/mag/mag-scene1.toml",
              "--connect", "quic/router:7447", "--secure", "/certs"]
