# The run of docker-compose.yml, secure: every process joins the router over QUIC (TLS 1.3) with its
# role's certificate and password, and the router enforces each role's access rules.
#   deploy/build-image.sh
#   target/release/mag certs --out deploy/certs --hosts router     # "router": the name clients connect to
#   docker-compose -f deploy/docker-compose.secure.yml up --scale actor=4 --exit-code-from learner
# The folder is mounted read-only at /certs; results land in deploy/runs/ (mounted at /runs).
version: "2.4"
services:
  router:
    image: mag:latest
    volumes: ["./certs:/certs:ro"]
    command: ["router", "--listen", "quic/0.0.0.0:7447", "--secure", "/certs"]
  learner:
    image: mag:latest
    depends_on: [router]
    volumes: ["./runs:/runs", "./certs:/certs:ro"]
    command: ["learner", "--run", "compose-secure", "--config", "/etc/mag/mag-scene1.toml", "--out", "/runs/compose-secure",
              "--connect", "quic/router:7447", "--secure", "/certs"]
  discriminator:
    image: mag:latest
    depends_on: [router]
    volumes: ["./runs:/runs", "./certs:/certs:ro"]
    command: ["discriminator", "--run", "compose-secure", "--config", "/etc/mag/mag-scene1.toml", "--out", "/runs/compose-secure",
              "--connect", "quic/router:7447", "--secure", "/certs"]
  actor:
    image: mag:latest
    depends_on: [router]
    volumes: ["./certs:/certs:ro"]
    command: ["actor", "--run", "compose-secure", "--config", "/etc/mag/mag-scene1.toml",
              "--connect", "quic/router:7447", "--secure", "/certs"]
