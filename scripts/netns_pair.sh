#!/usr/bin/env bash
# Two Linux network namespaces joined by a veth pair: the simulator in one, the predictor in the
# other, so that DDS discovery and data cross a real (virtual) link. Needs root and `ip netns`.
#
#   scripts/netns_pair.sh SIMULATOR_COMMAND PREDICTOR_COMMAND
#
# The predictor command starts first (in namespace <tag>_pred), then the simulator command (in
# <tag>_sim); when the simulator command exits, the predictor is stopped (SIGINT, then SIGKILL),
# the link's packet counters are printed, and both namespaces (and so the veth pair) are
# deleted, also on Ctrl-C or an error. The script exits with the simulator command's code.
# Fast DDS runs over UDPv4 only (no shared memory, which would bypass the link), with
# ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET and the peer as a static peer. Environment:
#   NETNS_TAG (default dc<pid>, at most 10 characters), NETNS_SUBNET (default 10.233.<pid % 250>)
set -euo pipefail

if [ "$#" -ne 2 ]; then
  sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'
  exit 2
fi
sim_cmd=$1
pred_cmd=$2
tag=${NETNS_TAG:-dc$$}
tag=${tag:0:10}
subnet=${NETNS_SUBNET:-10.233.$(($$ % 250))}
ns_sim=${tag}_sim
ns_pred=${tag}_pred
dev_sim=${tag}s
dev_pred=${tag}p
pred_pid=""

cleanup() {
  local rc=$?
  if [ -n "$pred_pid" ] && kill -0 "$pred_pid" 2>/dev/null; then
    kill -INT "$pred_pid" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$pred_pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$pred_pid" 2>/dev/null || true
    wait "$pred_pid" 2>/dev/null || true
  fi
  ip netns del "$ns_sim" 2>/dev/null || true
  ip netns del "$ns_pred" 2>/dev/null || true
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

ip netns add "$ns_sim"
ip netns add "$ns_pred"
ip link add "$dev_sim" type veth peer name "$dev_pred"
ip link set "$dev_sim" netns "$ns_sim"
ip link set "$dev_pred" netns "$ns_pred"
ip -n "$ns_sim" addr add "$subnet.1/24" dev "$dev_sim"
ip -n "$ns_pred" addr add "$subnet.2/24" dev "$dev_pred"
for pair in "$ns_sim:$dev_sim" "$ns_pred:$dev_pred"; do
  ns=${pair%%:*}
  dev=${pair##*:}
  ip -n "$ns" link set lo up
  ip -n "$ns" link set "$dev" up
  ip -n "$ns" route add 224.0.0.0/4 dev "$dev"  # DDS discovery multicast over the link
done
echo "netns_pair: $ns_sim ($subnet.1) <-> $ns_pred ($subnet.2) over veth $dev_sim/$dev_pred"
if command -v ping >/dev/null; then
  ip netns exec "$ns_sim" ping -c 3 -i 0.2 -q "$subnet.2" | tail -1 || true
fi

export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
export FASTDDS_BUILTIN_TRANSPORTS=UDPv4
ROS_STATIC_PEERS=$subnet.1 ip netns exec "$ns_pred" bash -c "$pred_cmd" &
pred_pid=$!
set +e
ROS_STATIC_PEERS=$subnet.2 ip netns exec "$ns_sim" bash -c "$sim_cmd"
sim_rc=$?
set -e
echo "netns_pair: simulator exited with $sim_rc; link counters ($dev_sim):"
ip -n "$ns_sim" -s link show "$dev_sim"
exit "$sim_rc"
