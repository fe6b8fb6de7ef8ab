# The service graph of one robot pair, for containers (`docker compose --profile sim up`) and for local
# processes (`sbd up --profile sim`, which reads this file and runs each command as a child process in
# client mode against its own router). Every command is an `sbd …` line of docs/WIRE.md §6.

x-sbd: &sbd
  image: sbd:latest
  build: .
  restart: on-failure
  depends_on: [router]
  environment:
    PYTHONUNBUFFERED: "1"

# the secure profile's services: TLS clients of secure-router, with the certificates `certs` made (docs/SECURITY.md)
x-secure: &secure
  image: sbd:latest
  build: .
  restart: on-failure
  profiles: [secure]
  depends_on: [secure-router]
  volumes: ["sbd-certs:/certs:ro"]
  environment:
    PYTHONUNBUFFERED: "1"

services:
  router:
    image: sbd:latest
    build: .
    restart: on-failure
    command: sbd router --listen tcp/0.0.0.0:7447
    ports: ["7447:7447"]

  # -- simulation: a person, a scripted teacher, and a simulated Create -----------------------------------
  walker:
    <<: *sbd
    profiles: [sim]
    command: sbd run tracker --source sim-walker --entity person --seed 1 --mode client --connect tcp/router:7447
  teacher:
    <<: *sbd
    profiles: [sim]
    command: sbd run tracker --source sim-demonstrator --style polite --entity broom --leader person --seed 2 --mode client --connect tcp/router:7447
  robot:
    <<: *sbd
    profiles: [sim]
    command: sbd run device --driver sim-create --robot robot1 --mode client --connect tcp/router:7447
  kinematics:
    <<: *sbd
    profiles: [sim]
    command: sbd run kinematics --robot robot1 --model create --leader person --mode client --connect tcp/router:7447

  # -- hardware: a webcam over the floor, an iRobot Create 2 on a USB serial cable, the teaching box ---------
  # The camera is the pose source of the person (shoe markers 7+8), the robot (12) and the teacher's broomstick
  # robot (20), on the floor calibration data/floor.json (sbd calibrate camera, docs/TRACKERS.md). The Create
  # and its kinematics read one body, create2. Another device path on the host: edit the HOST side of
  # `devices` (HOST:CONTAINER), or give `sbd up --device HOST:CONTAINER`. `sbd up --profile hardware --check`
  # opens every device and says what is missing.
  camera:
    <<: *sbd
    profiles: [hardware]
    devices: ["/dev/video0:/dev/video0"]
    volumes: ["sbd-data:/app/data"]
    command: sbd run tracker --source aruco --camera /dev/video0 --markers 7+8:person,12:robot1,20:broom --calibration data/floor.json --mode client --connect tcp/router:7447
  create:
    <<: *sbd
    profiles: [hardware]
    devices: ["/dev/ttyUSB0:/dev/ttyUSB0"]
    command: sbd run device --driver create --robot robot1 --port /dev/ttyUSB0 --profile create2 --mode client --connect tcp/router:7447
  create-kinematics:
    <<: *sbd
    profiles: [hardware]
    command: sbd run kinematics --robot robot1 --model create --leader person --body create2 --mode client --connect tcp/router:7447
  buttons:
    <<: *sbd
    profiles: [hardware]
    devices: ["/dev/ttyACM0:/dev/ttyACM0"]
    command: sbd run device --driver arduino --device box --port /dev/ttyACM0 --mode client --connect tcp/router:7447

  # -- the learning, the teaching box's interaction and the dashboard, for either profile ----------------------
  matcher:
    <<: *sbd
    profiles: [sim, hardware]
    volumes: ["sbd-data:/app/data"]
    command: sbd run matcher --robot robot1 --leader person --teacher broom --features planar --data-dir data/robot1 --mode client --connect tcp/router:7447
  ui:
    <<: *sbd
    profiles: [sim, hardware]
    command: sbd run ui-buttons --device box --mode client --connect tcp/router:7447
  # published on the host's loopback only; in its container it binds every interface, so it asks for the token
  # it prints (docker compose logs dashboard). `sbd up` serves it on 127.0.0.1:8080 (the ports mapping).
  dashboard:
    <<: *sbd
    profiles: [sim, hardware, arm]
    ports: ["127.0.0.1:8080:8080"]
    command: sbd run dashboard --http 0.0.0.0:8080 --mode client --connect tcp/router:7447

  # -- arm: a simulated SO-101 arm (MuJoCo), its resolved-motion-rate kinematics and its motion programs ------
  arm:
    <<: *sbd
    profiles: [arm]
    command: sbd run device --driver sim-arm --robot arm1 --body so101 --mode client --connect tcp/router:7447
  arm-kinematics:
    <<: *sbd
    profiles: [arm]
    command: sbd run kinematics --robot arm1 --model arm --body so101 --mode client --connect tcp/router:7447
  motions:
    <<: *sbd
    profiles: [arm]
    volumes: ["sbd-data:/app/data"]
    command: sbd run motions --robot arm1 --data-dir data/motions --mode client --connect tcp/router:7447
  arm-ui:
    <<: *sbd
    profiles: [arm]
    command: sbd run ui-buttons --device arm-box --robot arm1 --mode client --connect tcp/router:7447

  # -- secure: the simulated graph over mutual TLS, the router enforcing the graph's access control ---------
  # `docker compose --profile secure up`; locally the same is `sbd security init --dir DIR && sbd up --tls DIR`
  certs:
    image: sbd:latest
    build: .
    profiles: [secure]
    volumes: ["sbd-certs:/certs"]
    command: sbd security init --dir /certs --hosts secure-router
  secure-router:
    image: sbd:latest
    build: .
    restart: on-failure
    profiles: [secure]
    depends_on:
      certs: {condition: service_completed_successfully}
    volumes: ["sbd-certs:/certs:ro"]
    command: sbd router --listen tls/0.0.0.0:7448 --tls /certs --acl /certs/acl.json
    ports: ["7448:7448"]
  secure-walker:
    <<: *secure
    command: sbd run tracker --source sim-walker --entity person --seed 1 --tls /certs --connect tls/secure-router:7448
  secure-teacher:
    <<: *secure
    command: sbd run tracker --source sim-demonstrator --style polite --entity broom --leader person --seed 2 --tls /certs --connect tls/secure-router:7448
  secure-robot:
    <<: *secure
    command: sbd run device --driver sim-create --robot robot1 --tls /certs --connect tls/secure-router:7448
  secure-matcher:
    <<: *secure
    volumes: ["sbd-certs:/certs:ro", "sbd-data:/app/data"]
    command: sbd run matcher --robot robot1 --leader person --teacher broom --features planar --data-dir data/robot1 --tls /certs --connect tls/secure-router:7448
  secure-kinematics:
    <<: *secure
    command: sbd run kinematics --robot robot1 --model create --leader person --tls /certs --connect tls/secure-router:7448
  secure-ui:
    <<: *secure
    command: sbd run ui-buttons --device box --tls /certs --connect tls/secure-router:7448
  secure-dashboard:
    <<: *secure
    ports: ["127.0.0.1:8443:8080"]
    command: sbd run dashboard --http 0.0.0.0:8080 --tls /certs --connect tls/secure-router:7448

volumes:
  sbd-data: {}
  sbd-certs: {}
