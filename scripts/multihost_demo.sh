#!/usr/bin/env bash
# The demo on two "hosts": two network namespaces joined by a veth pair.
#
#   host A (namespace blh_a_<pid>, 10.231.0.1/24): planner_node and the demo client (`bezier_leap demo`)
#   host B (namespace blh_b_<pid>, 10.231.0.2/24): hw_bridge, controller_node, recorder
#
# The nodes talk DDS over the veth only. Each host's nodes get a Fast DDS profile made from
# config/fastdds_two_hosts.xml: UDPv4 only (no shared-memory transport, which processes in
# different namespaces could otherwise share through /dev/shm), no multicast, initial peers = the
# host's loopback and the other host's address. ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT makes
# the RMW use that profile as it is: in Jazzy's rmw_fastrtps, LOCALHOST (with ROS_STATIC_PEERS)
# replaces the transports by its own shared-memory + UDPv4 pair, and SYSTEM_DEFAULT ignores
# ROS_STATIC_PEERS, so the peer is named in the profile. The demo is `bezier_leap demo --json` with
# per-node command prefixes (`ip netns exec NS`) and environments, the same run as the local demo. Prints the demo's JSON summary with a "multihost" object added: the namespaces, the
# addresses, the discovery settings, the veth's byte and packet counters of the run (the DDS
# traffic between the hosts), and from a once-a-second sample the largest number of processes in
# each namespace and of those mapping a Fast DDS shared-memory segment (0 expected). Extra arguments go to `bezier_leap demo` (e.g. --no-plots --out DIR).
#
# Needs root (CAP_NET_ADMIN, CAP_SYS_ADMIN for `ip netns`); exits 77 when namespaces cannot be
# created. The namespaces (and with them the veth pair) and every process started in them are
# removed on exit, also on failure or a signal. ROS_DOMAIN_ID is passed through to all nodes.
# Environment: MULTIHOST_TIMEOUT_S (wall limit of the demo, default 400), MULTIHOST_NET (the
# first three octets of the /24, default 10.231.0).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${BEZIER_LEAP_VENV:-$ROOT/.venv}"
NET="${MULTIHOST_NET:-10.231.0}"
LIMIT="${MULTIHOST_TIMEOUT_S:-400}"
NS_A="blh_a_$$"
NS_B="blh_b_$$"
IF_A="blha$$"
IF_B="blhb$$"
IP_A="$NET.1"
IP_B="$NET.2"
WORK="$(mktemp -d -t bezier_leap_multihost.XXXXXX)"
DEMO_PID=""
SAMPLER_PID=""

log() { echo "multihost_demo: $*" >&2; }

cleanup() {
    local rc=$?
    trap - EXIT INT TERM
    [[ -n "$SAMPLER_PID" ]] && kill "$SAMPLER_PID" 2>/dev/null
    if [[ -n "$DEMO_PID" ]] && kill -0 "$DEMO_PID" 2>/dev/null; then
        kill -INT "$DEMO_PID" 2>/dev/null || true
        sleep 3
        kill -KILL "$DEMO_PID" 2>/dev/null || true
    fi
    for ns in "$NS_A" "$NS_B"; do
        if ip netns list 2>/dev/null | grep -qw "$ns"; then
            # every process still in the namespace was started by this script
            for pid in $(ip netns pids "$ns" 2>/dev/null); do
                kill -KILL "$pid" 2>/dev/null || true
            done
            ip netns del "$ns" 2>/dev/null || log "could not delete namespace $ns"
        fi
    done
    rm -rf "$WORK"
    exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

if ! command -v ip >/dev/null; then
    log "cannot create network namespaces: the ip command (iproute2) is missing"
    exit 77
fi
if ! err="$(ip netns add "$NS_A" 2>&1)"; then
    log "cannot create network namespaces (needs root / CAP_NET_ADMIN): $err"
    exit 77
fi
ip netns add "$NS_B"
ip link add "$IF_A" netns "$NS_A" type veth peer name "$IF_B" netns "$NS_B"
for side in "A $NS_A $IF_A $IP_A" "B $NS_B $IF_B $IP_B"; do
    read -r _ ns ifname addr <<<"$side"
    ip -n "$ns" link set lo up          # the nodes of one host discover each other on loopback
    # no IPv6 on the link: its neighbour discovery would only add noise to the counters
    ip netns exec "$ns" sysctl -qw "net.ipv6.conf.$ifname.disable_ipv6=1" || true
    ip -n "$ns" addr add "$addr/24" dev "$ifname"
    ip -n "$ns" link set "$ifname" up
done
log "host A: $NS_A $IF_A $IP_A (planner, demo client); host B: $NS_B $IF_B $IP_B (bridge, controller, recorder)"

counters() {  # "rx_bytes tx_bytes rx_packets tx_packets" of the veth end in namespace $1
    ip netns exec "$1" sh -c "cd /sys/class/net/$2/statistics && echo \$(cat rx_bytes tx_bytes rx_packets tx_packets)"
}
read -r a_rx0 a_tx0 a_rxp0 a_txp0 <<<"$(counters "$NS_A" "$IF_A")"

# the Fast DDS profile of each host: its peer is the other host
sed "s/@PEER_ADDRESS@/$IP_B/" "$ROOT/config/fastdds_two_hosts.xml" >"$WORK/fastdds_a.xml"
sed "s/@PEER_ADDRESS@/$IP_A/" "$ROOT/config/fastdds_two_hosts.xml" >"$WORK/fastdds_b.xml"
export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
unset ROS_LOCALHOST_ONLY ROS_STATIC_PEERS FASTDDS_BUILTIN_TRANSPORTS FASTDDS_DEFAULT_PROFILES_FILE
host_b=()
for node in bridge controller recorder driver_sim; do
    host_b+=(--node-prefix "$node=ip netns exec $NS_B" --node-env "$node=FASTRTPS_DEFAULT_PROFILES_FILE=$WORK/fastdds_b.xml")
done
# Once a second while the demo runs: how many processes are in each namespace, and how many of
# them map a Fast DDS shared-memory segment (/dev/shm/fastrtps_*): with UDPv4 only, none may.
sample() {
    local a b shm pid
    while true; do
        a=$(ip netns pids "$NS_A" 2>/dev/null | wc -l)
        b=$(ip netns pids "$NS_B" 2>/dev/null | wc -l)
        shm=0
        for pid in $(ip netns pids "$NS_A" 2>/dev/null) $(ip netns pids "$NS_B" 2>/dev/null); do
            grep -qs /dev/shm/fastrtps "/proc/$pid/maps" && shm=$((shm + 1))
        done
        echo "$a $b $shm" >>"$WORK/samples"
        sleep 1
    done
}
# the demo process (client node) on host A; the planner inherits its environment and namespace
set +e
ip netns exec "$NS_A" env FASTRTPS_DEFAULT_PROFILES_FILE="$WORK/fastdds_a.xml" \
    timeout -k 10 "$LIMIT" "$VENV/bin/bezier_leap" demo --json \
    --node-prefix "planner=ip netns exec $NS_A" "${host_b[@]}" "$@" >"$WORK/summary.json" &
DEMO_PID=$!
sample &
SAMPLER_PID=$!
wait "$DEMO_PID"
demo_rc=$?
DEMO_PID=""
kill "$SAMPLER_PID" 2>/dev/null
wait "$SAMPLER_PID" 2>/dev/null
SAMPLER_PID=""
set -e
touch "$WORK/samples"
read -r max_a max_b max_shm <<<"$(awk '{for (i = 1; i <= 3; i++) if ($i > m[i]) m[i] = $i}
                                      END {print m[1] + 0, m[2] + 0, m[3] + 0}' "$WORK/samples")"
read -r a_rx1 a_tx1 a_rxp1 a_txp1 <<<"$(counters "$NS_A" "$IF_A")"

if [[ ! -s "$WORK/summary.json" ]]; then
    log "the demo printed no summary (exit code $demo_rc)"
    exit "$(( demo_rc == 0 ? 1 : demo_rc ))"
fi
"$VENV/bin/python" - "$WORK/summary.json" <<PY
import json, sys
s = json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])
s["multihost"] = {
    "host_a": {"netns": "$NS_A", "interface": "$IF_A", "address": "$IP_A", "nodes": ["planner_node", "demo"]},
    "host_b": {"netns": "$NS_B", "interface": "$IF_B", "address": "$IP_B",
               "nodes": ["hw_bridge", "controller_node", "recorder"]},
    "discovery": {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT", "multicast": False,
                  "initial_peers": {"a": ["127.0.0.1", "$IP_B"], "b": ["127.0.0.1", "$IP_A"]}},
    "transport": "UDPv4 only (config/fastdds_two_hosts.xml)",
    "ros_domain_id": "${ROS_DOMAIN_ID:-reserved by the demo}",
    "veth": {"a_to_b_bytes": $a_tx1 - $a_tx0, "b_to_a_bytes": $a_rx1 - $a_rx0,
             "a_to_b_packets": $a_txp1 - $a_txp0, "b_to_a_packets": $a_rxp1 - $a_rxp0},
    "processes_max": {"a": $max_a, "b": $max_b},
    "shm_mapping_processes_max": $max_shm,
    "demo_exit_code": $demo_rc,
}
print(json.dumps(s))
PY
exit "$demo_rc"
