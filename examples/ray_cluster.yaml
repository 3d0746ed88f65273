# An example Ray cluster for `mavsim sweep --engine ray --address auto` (docs/SCALE.md).
# Launch with `ray up examples/ray_cluster.yaml` (Ray's cluster launcher, on machines you own
# and reach over SSH); tear down with `ray down examples/ray_cluster.yaml`.
# Every node needs the same mavsim (same commit, same detector weights) in the same Python.
cluster_name: mavsim-sweep
max_workers: 4

provider:
  type: local
  head_ip: 10.0.0.10            # the head machine (replace with yours)
  worker_ips: [10.0.0.11, 10.0.0.12, 10.0.0.13, 10.0.0.14]

auth:
  ssh_user: researcher
  ssh_private_key: ~/.ssh/id_ed25519

# install the same mavsim everywhere: torch pinned first (a plain install pulls a CUDA build)
setup_commands:
  - python3 -m venv ~/mavsim-venv
  - ~/mavsim-venv/bin/pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu
  - ~/mavsim-venv/bin/pip install 'mavsim[ray] @ git+https://example.org/your/mavsim@COMMIT'

# the head listens on the cluster's private network only (not 0.0.0.0 on a public interface);
# the dashboard stays off: nothing but Ray's own ports are open between the nodes
head_start_ray_commands:
  - ~/mavsim-venv/bin/ray stop
  - >-
    RAY_USAGE_STATS_ENABLED=0 ~/mavsim-venv/bin/ray start --head --port 6379
    --node-ip-address 10.0.0.10 --include-dashboard=false --num-cpus 2
worker_start_ray_commands:
  - ~/mavsim-venv/bin/ray stop
  - >-
    RAY_USAGE_STATS_ENABLED=0 ~/mavsim-venv/bin/ray start --address 10.0.0.10:6379
    --num-cpus 2
