# The stack as containers, on the host's network so every packet stays on loopback (docs/operations.md).
#   profile sim (default):  router, vehicle-sim, mocap-sim and the gateway flying the demo mission
#   profile lab:            router and the gateway with the secure profile's key and credentials as
#                           secrets, fed by a real mocap bridge (mocap-vicon), flying a real autopilot
# `make compose-demo` builds the image and runs the sim profile until the mission completes.
# The project name is given on the command line (docker-compose -p mhg), as Debian's docker-compose 1.29 wants.


x-image: &image
  image: mpc-hil-gateway:dev
  network_mode: host

services:
  router:
    <<: *image
    profiles: [sim]
    command: ["mhg-router", "--listen", "tcp/127.0.0.1:7447"]
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "python3", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 2).close()"]
      interval: 2s
      timeout: 3s
      retries: 10

  vehicle-sim:
    <<: *image
    profiles: [sim]
    command: ["mhg-vehicle-sim", "--config", "/etc/mhg/vehicle_sim.toml"]
    volumes:
      - ./configs:/etc/mhg:ro
    restart: unless-stopped
    depends_on:
      router:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python3", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:9465/metrics', timeout=2)"]
      interval: 2s
      timeout: 3s
      retries: 15

  mocap-sim:
    <<: *image
    profiles: [sim]
    command: ["mhg-mocap", "--config", "/etc/mhg/mocap.toml"]
    volumes:
      - ./configs:/etc/mhg:ro
    restart: unless-stopped
    depends_on:
      router:
        condition: service_healthy
      vehicle-sim:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python3", "-c", "import os; os.kill(1, 0)"]
      interval: 5s
      timeout: 3s
      retries: 3

  gateway:
    <<: *image
    profiles: [sim]
    command: ["mhg-gateway", "--config", "/etc/mhg/gateway.toml", "--log-dir", "/var/log/mhg", "--log-format", "json"]
    volumes:
      - ./configs:/etc/mhg:ro
      - gateway-logs:/var/log/mhg
    restart: on-failure
    stop_grace_period: 30s   # SIGTERM lands a flying vehicle in at most 20 s
    depends_on:
      router:
        condition: service_healthy
      vehicle-sim:
        condition: service_healthy
      mocap-sim:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "mhg-cli", "health", "--config", "/etc/mhg/gateway.toml"]
      interval: 5s
      timeout: 5s
      start_period: 20s
      retries: 3

  router-lab:
    <<: *image
    profiles: [lab]
    user: "${MHG_UID:-1000}"  # compose bind-mounts secrets with their host owner and mode 0600
    command: ["mhg-router", "--config", "/etc/mhg/router-lab.json5"]
    volumes:
      - ./configs:/etc/mhg:ro
    secrets: [zenoh_ca, router_cert, router_key, zenoh_users]
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "python3", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 2).close()"]
      interval: 2s
      timeout: 3s
      retries: 10

  mocap-vicon:
    <<: *image
    profiles: [lab]
    user: "${MHG_UID:-1000}"  # compose bind-mounts secrets with their host owner and mode 0600
    command: ["mhg-mocap", "--config", "/etc/mhg/mocap-vicon.toml"]
    volumes:
      - ./configs:/etc/mhg:ro
    secrets: [zenoh_ca, mocap_cert, mocap_key, mocap_password]
    restart: unless-stopped
    depends_on:
      router-lab:
        condition: service_healthy

  gateway-lab:
    <<: *image
    profiles: [lab]
    user: "${MHG_UID:-1000}"  # compose bind-mounts secrets with their host owner and mode 0600
    command: ["mhg-gateway", "--config", "/etc/mhg/gateway-lab.toml", "--log-dir", "/var/log/mhg", "--log-format", "json"]
    volumes:
      - ./configs:/etc/mhg:ro
      - gateway-logs:/var/log/mhg
    secrets: [signing_key, zenoh_ca, gateway_cert, gateway_key, gateway_password]
    restart: on-failure
    stop_grace_period: 30s
    depends_on:
      router-lab:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "mhg-cli", "health", "--config", "/etc/mhg/gateway-lab.toml", "--vehicles"]
      interval: 5s
      timeout: 5s
      start_period: 20s
      retries: 3

# The lab profile's secrets: `make certs` makes a local set in configs/secure/certs; a lab uses its own CA.
secrets:
  signing_key:
    file: ../configs/secure/certs/vehicle1.key
  zenoh_ca:
    file: ../configs/secure/certs/ca.pem
  zenoh_users:
    file: ../configs/secure/certs/users.txt
  router_cert:
    file: ../configs/secure/certs/router.pem
  router_key:
    file: ../configs/secure/certs/router-key.pem
  mocap_cert:
    file: ../configs/secure/certs/mocap.pem
  mocap_key:
    file: ../configs/secure/certs/mocap-key.pem
  mocap_password:
    file: ../configs/secure/certs/mocap.password
  gateway_cert:
    file: ../configs/secure/certs/gateway.pem
  gateway_key:
    file: ../configs/secure/certs/gateway-key.pem
  gateway_password:
    file: ../configs/secure/certs/gateway.password

volumes:
  gateway-logs:
