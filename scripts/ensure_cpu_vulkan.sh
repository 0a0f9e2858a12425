#!/usr/bin/env bash
# Make sure SAPIEN 3 can render on this machine.
#
# SAPIEN 3 renders through Vulkan. With an NVIDIA driver nothing is needed. Without a GPU it needs
# Mesa's CPU Vulkan driver (lavapipe, Debian package mesa-vulkan-drivers) at version >= 24.3, which
# has VK_KHR_external_semaphore_fd. Debian 12 ships 22.3 (SAPIEN then fails with "failed to find a
# rendering device"); its bookworm-backports suite and Debian 13 ship 25.x.
#
# What it does:
#   - NVIDIA driver present, or mesa-vulkan-drivers >= 24.3 already installed: nothing.
#   - Debian 12: adds the bookworm-backports suite to the machine's existing apt source entry for the
#     main Debian archive (if not there yet), then installs mesa-vulkan-drivers + libvulkan1 from it.
#   - Debian 13 or later: installs mesa-vulkan-drivers + libvulkan1.
#   - Anything else: says what is needed and exits 0 (python -m hpd_rearrange.render_check reports).
# It is idempotent: once Vulkan is ready a run only says so.
#
# Usage: scripts/ensure_cpu_vulkan.sh                  # the whole check / install
#        scripts/ensure_cpu_vulkan.sh --edit-sources-only
#            only add bookworm-backports to the apt sources (no apt-get); with APT_SOURCES_DIR and
#            APT_SOURCES_LIST pointing at copies this is what tests/test_setup_script.py runs.
#
# Overridable paths (for tests): APT_SOURCES_DIR (default /etc/apt/sources.list.d),
# APT_SOURCES_LIST (default /etc/apt/sources.list), OS_RELEASE (default /etc/os-release).
set -euo pipefail

MIN_MESA=24.3
PACKAGES=(mesa-vulkan-drivers libvulkan1)
APT_SOURCES_DIR=${APT_SOURCES_DIR:-/etc/apt/sources.list.d}
APT_SOURCES_LIST=${APT_SOURCES_LIST:-/etc/apt/sources.list}
OS_RELEASE=${OS_RELEASE:-/etc/os-release}
BACKPORTS_LIST_NAME=bookworm-backports.list   # written only for one-line-format machines

log() { echo "[ensure_cpu_vulkan] $*"; }

# ---------------------------------------------------------------------------------------------
# Detection
# ---------------------------------------------------------------------------------------------

have_nvidia_driver() {
    if command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi -L >/dev/null 2>&1; then
        return 0
    fi
    local f
    for f in /usr/share/vulkan/icd.d/nvidia*.json /etc/vulkan/icd.d/nvidia*.json; do
        [[ -e $f ]] && return 0
    done
    return 1
}

# Installed version of a Debian package, empty if not installed (or no dpkg).
installed_version() {
    command -v dpkg-query >/dev/null 2>&1 || return 0
    local out
    out=$(dpkg-query -W -f='${Status}\t${Version}' "$1" 2>/dev/null || true)
    [[ $out == "install ok installed"$'\t'* ]] && echo "${out#*$'\t'}"
    return 0
}

mesa_ok() {
    local v
    v=$(installed_version mesa-vulkan-drivers)
    [[ -n $v ]] && [[ -n $(installed_version libvulkan1) ]] && dpkg --compare-versions "$v" ge "$MIN_MESA"
}

os_field() {  # os_field ID -> value from /etc/os-release, empty if unknown
    [[ -r $OS_RELEASE ]] || return 0
    (set +u; . "$OS_RELEASE"; eval "echo \"\${$1:-}\"")
}

# ---------------------------------------------------------------------------------------------
# apt sources: add bookworm-backports next to the main Debian archive entry
# ---------------------------------------------------------------------------------------------

sources_files() {  # sources_files sources|list -> existing files of that format, one per line
    local f
    if [[ $1 == list && -f $APT_SOURCES_LIST ]]; then echo "$APT_SOURCES_LIST"; fi
    for f in "$APT_SOURCES_DIR"/*."$1"; do
        [[ -f $f ]] && echo "$f"
    done
    return 0
}

backports_present() {
    local f
    while IFS= read -r f; do
        grep -Eiq '^[[:space:]]*Suites:(.*[[:space:]])?bookworm-backports([[:space:]]|$)' "$f" && return 0
    done < <(sources_files sources)
    while IFS= read -r f; do
        grep -Eq '^[[:space:]]*deb[[:space:]].*[[:space:]]bookworm-backports([[:space:]]|$)' "$f" && return 0
    done < <(sources_files list)
    return 1
}

# The main Debian archive: a URI whose path ends in /debian (or a snapshot of it, .../debian/<time>Z),
# with the "main" component. This leaves out .../debian-security and third-party repositories that
# happen to sit under a /debian path (they have their own components, e.g. "stable").
#
# deb822 (*.sources): append " bookworm-backports" to the Suites: line of every enabled "deb" stanza
# whose Suites include "bookworm" and whose URIs/Components are the main archive. Prints how many
# stanzas it edited; the file is rewritten in place (same owner and mode) only if that is > 0.
edit_deb822() {
    local f=$1 tmp
    tmp=$(mktemp)
    # shellcheck disable=SC2016
    awk -v countfile="$tmp.count" '
        function reset() { n = 0; suites = 0; is_deb = 0; bookworm = 0; main_uri = 0; main_comp = 0; enabled = 1 }
        function flush(   i) {
            for (i = 1; i <= n; i++) {
                if (i == suites && is_deb && bookworm && main_uri && main_comp && enabled) {
                    sub(/[ \t]+$/, "", buf[i]); print buf[i] " bookworm-backports"; changed++
                } else print buf[i]
            }
            reset()
        }
        BEGIN { reset(); changed = 0 }
        /^[ \t]*$/ { flush(); print; next }
        {
            buf[++n] = $0
            if ($0 ~ /^[#\t ]/ || index($0, ":") == 0) next   # comment or continuation line
            key = tolower(substr($0, 1, index($0, ":") - 1))
            val = " " substr($0, index($0, ":") + 1) " "
            gsub(/[ \t]+/, " ", val)
            if (key == "types") is_deb = (val ~ / deb /)
            else if (key == "suites") { suites = n; bookworm = (val ~ / bookworm /) }
            else if (key == "uris") main_uri = (val ~ /\/debian(\/[0-9]+T[0-9]+Z)?\/? /)
            else if (key == "components") main_comp = (val ~ / main /)
            else if (key == "enabled") enabled = (tolower(val) !~ / no /)
        }
        END { flush(); print changed > countfile }
    ' "$f" >"$tmp" || { rm -f "$tmp" "$tmp.count"; return 1; }
    local count
    count=$(cat "$tmp.count")
    if [[ $count -gt 0 ]]; then cat "$tmp" >"$f"; fi
    rm -f "$tmp" "$tmp.count"
    echo "$count"
}

# One-line format: for every "deb [opts] <main archive uri> bookworm <components with main>" line
# print the matching bookworm-backports line.
backports_lines_for() {
    awk '
        /^[ \t]*deb[ \t]/ {
            line = $0; sub(/#.*/, "", line); sub(/^[ \t]+/, "", line); sub(/[ \t]+$/, "", line)
            nt = split(line, t, /[ \t]+/); i = 2; opts = ""
            if (t[i] ~ /^\[/) {                      # [ options ], possibly spread over tokens
                while (i < nt && t[i] !~ /\]$/) { opts = opts " " t[i]; i++ }
                opts = opts " " t[i]; i++
            }
            uri = t[i]; suite = t[i + 1]; comps = ""
            for (j = i + 2; j <= nt; j++) comps = comps " " t[j]
            if (suite == "bookworm" && uri ~ /\/debian(\/[0-9]+T[0-9]+Z)?\/?$/ && (comps " ") ~ / main /)
                print "deb" opts " " uri " bookworm-backports" comps
        }
    ' "$@"
}

add_backports_suite() {
    if backports_present; then
        log "apt sources: bookworm-backports is already configured; not changing them"
        return 0
    fi
    local f count edited=0 lines list_files
    while IFS= read -r f; do
        count=$(edit_deb822 "$f")
        if [[ $count -gt 0 ]]; then
            log "apt sources: appended bookworm-backports to the Suites: line in $f"
            edited=$((edited + count))
        fi
    done < <(sources_files sources)

    mapfile -t list_files < <(sources_files list)
    if [[ ${#list_files[@]} -gt 0 ]]; then
        lines=$(backports_lines_for "${list_files[@]}" | awk '!seen[$0]++')
        if [[ -n $lines ]]; then
            {
                echo "# Added by hpd_rearrange scripts/ensure_cpu_vulkan.sh (Mesa lavapipe >= $MIN_MESA"
                echo "# for SAPIEN CPU rendering): bookworm-backports next to the existing bookworm entries."
                echo "$lines"
            } >"$APT_SOURCES_DIR/$BACKPORTS_LIST_NAME"
            log "apt sources: wrote $APT_SOURCES_DIR/$BACKPORTS_LIST_NAME:"
            sed 's/^/    /' <<<"$lines"
            edited=$((edited + 1))
        fi
    fi

    if [[ $edited -eq 0 ]]; then
        log "apt sources: found no bookworm entry for the main Debian archive in $APT_SOURCES_LIST"
        log "or $APT_SOURCES_DIR/*.sources|*.list, so bookworm-backports was not added."
        log "Add the bookworm-backports suite for your Debian mirror by hand, then run:"
        log "    apt-get update && apt-get install -y -t bookworm-backports ${PACKAGES[*]}"
        return 2
    fi
    return 0
}

# ---------------------------------------------------------------------------------------------
# Installing
# ---------------------------------------------------------------------------------------------

APT_GET=(env DEBIAN_FRONTEND=noninteractive apt-get -q -y -o Dpkg::Use-Pty=0)

# Re-run this script as root if needed; print what to run if that is impossible.
need_root() {  # uses $MANUAL: the commands to print when neither root nor sudo
    [[ $EUID -eq 0 ]] && return 0
    # sudo may ask for a password only where someone can type it (not in CI, no stdin).
    if command -v sudo >/dev/null 2>&1 && { [[ -t 0 ]] || sudo -n true 2>/dev/null; }; then
        log "not root: re-running with sudo"
        exec sudo bash "$0"
    fi
    log "installing needs root, and sudo is not available (or needs a password and there is no"
    log "terminal to type it). As root, run:"
    log "    bash $(realpath "$0")"
    log "or by hand:"
    printf '    %s\n' "$MANUAL"
    log "Continuing without it: SAPIEN rendering will not work until then (state-mode envs do)."
    exit 0
}

main() {
    if [[ ${1:-} == --edit-sources-only ]]; then
        add_backports_suite
        return
    elif [[ $# -gt 0 ]]; then
        echo "usage: $0 [--edit-sources-only]" >&2
        return 64
    fi

    if have_nvidia_driver; then
        log "NVIDIA driver found: using the GPU's Vulkan driver; changing nothing"
        return 0
    fi
    local v
    v=$(installed_version mesa-vulkan-drivers)
    if mesa_ok; then
        log "Vulkan is ready: mesa-vulkan-drivers $v (lavapipe >= $MIN_MESA) and libvulkan1 installed"
        return 0
    fi
    log "no NVIDIA driver, and mesa-vulkan-drivers is ${v:-not installed} (need >= $MIN_MESA for SAPIEN on CPU)"

    local id codename
    id=$(os_field ID)
    codename=$(os_field VERSION_CODENAME)
    if [[ $id == debian && $codename == bookworm ]]; then
        MANUAL="add the bookworm-backports suite to the apt entry of the main Debian archive
    (deb822: append ' bookworm-backports' to its 'Suites:' line in $APT_SOURCES_DIR/debian.sources)
    apt-get update
    apt-get install -y -t bookworm-backports ${PACKAGES[*]}"
        need_root
        if ! add_backports_suite; then
            log "Continuing without it: SAPIEN rendering will not work until then."
            return 0
        fi
        log "apt-get update"
        "${APT_GET[@]}" update
        log "apt-get install -t bookworm-backports ${PACKAGES[*]}"
        "${APT_GET[@]}" install -t bookworm-backports "${PACKAGES[@]}"
    elif [[ $id == debian && -n $codename ]]; then   # trixie (13) and later ship Mesa >= 25
        MANUAL="apt-get update
    apt-get install -y ${PACKAGES[*]}"
        need_root
        log "apt-get install ${PACKAGES[*]}"
        "${APT_GET[@]}" update
        "${APT_GET[@]}" install "${PACKAGES[@]}"
    else
        log "this is not Debian 12 or 13 (${id:-unknown} ${codename}); not installing anything."
        log "SAPIEN 3 rendering needs either a GPU Vulkan driver (e.g. NVIDIA), or Mesa's CPU Vulkan"
        log "driver lavapipe >= $MIN_MESA (the package is usually called mesa-vulkan-drivers or"
        log "mesa-vulkan-swrast) plus the Vulkan loader (libvulkan1 / vulkan-loader)."
        log "python -m hpd_rearrange.render_check tells whether rendering works."
        return 0
    fi

    v=$(installed_version mesa-vulkan-drivers)
    if mesa_ok; then
        log "Vulkan is ready: mesa-vulkan-drivers $v installed"
    else
        log "WARNING: after installing, mesa-vulkan-drivers is ${v:-not installed} (need >= $MIN_MESA)"
    fi
}

main "$@"
