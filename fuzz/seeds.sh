#!/usr/bin/env bash
# Builds the seed corpus of every fuzz target into fuzz/corpus/<target>/ (git-ignored: it is derived,
# never committed) from the repository's own data: takes from recordings/ (whole, small synthesized ones,
# and each device's raw reads for the device decoders), the EXO-1 test vectors, the glove test data and the
# captured EXO-1 session (drivers/tests/data/), small BVH clips and the glTF characters from tests/data/,
# Leap recordings cut to a few frames. MOCAPD_DATA points it at another folder laid out like tests/data/.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(dirname "$here")
data=${MOCAPD_DATA:-$root/tests/data}
corpus=$here/corpus
bin=$root/target/release
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

cd "$root"
cargo build --release --bin mocapd --example fuzz_seeds >&2
seeds=$bin/examples/fuzz_seeds
mocapd=$bin/mocapd

for t in exo1_stream exo1_driver fivedt_report cyberglove_stream opengloves_line bvh gltf_character \
    mcap_take leap_json calibration_json bonemap_toml studio_toml; do
    mkdir -p "$corpus/$t"
done

# Device decoders: each device's recorded reads, the drivers' test data and the exo1.md vectors.
"$seeds" raw "$tmp/raw" recordings/*.mcap
for f in "$tmp"/raw/*/*.bin; do
    case $(basename "$(dirname "$f")") in
        exo1*) cp "$f" "$corpus/exo1_stream/"; cp "$f" "$corpus/exo1_driver/" ;;
        cyber*) cp "$f" "$corpus/cyberglove_stream/" ;;
        *) cp "$f" "$corpus/exo1_stream/" ;;
    esac
done
grep -ohE '"([0-9a-f]{2} )+[0-9a-f]{2}"' drivers/tests/it/*.rs | tr -d '"' | sort -u | {
    i=0
    while read -r hex; do
        echo "$hex" | xxd -r -p >"$corpus/exo1_stream/vector-$i.bin"
        i=$((i + 1))
    done
}
# The captured EXO-1 session: its first 4 KiB (whole frames and a cut one).
head -c 4096 drivers/tests/data/captures/exo1-walk.bin >"$corpus/exo1_stream/capture-exo1-walk.bin"
cp "$corpus/exo1_stream/capture-exo1-walk.bin" "$corpus/exo1_driver/"
cp drivers/tests/data/5dt/*.bin "$corpus/fivedt_report/"
# The cyberglove target reads two format bytes first: 0x01 = 22 sensors, 0x00 = 18, 0x05 = 22 + status.
for f in drivers/tests/data/cyberglove/*.bin; do
    for fmt in '\x00\x00' '\x01\x00' '\x05\x00' '\x45\x00' '\x82\x16'; do
        { printf "$fmt"; head -c 8192 "$f"; } >"$corpus/cyberglove_stream/$(basename "$f" .bin)-$(echo "$fmt" | tr -d '\\x').bin"
    done
done
for f in drivers/tests/data/opengloves/*.bin; do
    { printf '\x00'; head -c 8192 "$f"; } >"$corpus/opengloves_line/$(basename "$f" .bin)-avr.bin"
    { printf '\x01'; head -c 8192 "$f"; } >"$corpus/opengloves_line/$(basename "$f" .bin)-esp.bin"
done

# Takes: small synthesized ones (with and without gloves), cut copies, and the recordings themselves.
motion=$data/motion
"$mocapd" synth "$motion/cmu_max_jumping_jacks.bvh" --seconds 0.05 --seed 1 --out "$tmp/small.mcap" >/dev/null 2>&1
"$mocapd" synth "$motion/cmu_max_jumping_jacks.bvh" --seconds 0.05 --seed 1 \
    --left-hand "$motion/hand/leap_grab.json" --glove cyberglove22 --out "$tmp/gloves.mcap" >/dev/null 2>&1
for f in "$tmp/small.mcap" "$tmp/gloves.mcap"; do
    n=$(stat -c %s "$f")
    cp "$f" "$corpus/mcap_take/"
    for cut in 2 3 5; do head -c $((n * (cut - 1) / cut)) "$f" >"$corpus/mcap_take/$(basename "$f" .mcap)-cut$cut.mcap"; done
done
"$seeds" raw "$tmp/rawsmall" "$tmp/small.mcap" "$tmp/gloves.mcap"
find "$tmp/rawsmall" -path '*exo1*' -name '*.bin' -exec cp {} "$corpus/exo1_driver/" \;
cp recordings/exo1-walk.mcap "$corpus/mcap_take/"

# BVH: every clip cut to a few frames (keeps each file's quirks: CRLF, tabs, no leading zero).
for f in "$motion"/*.bvh; do
    "$seeds" bvh "$corpus/bvh/$(basename "$f")" "$f" 3
done
# glTF/GLB characters, and a BVH character.
cp "$data"/characters/*.gl* "$corpus/gltf_character/"
# Leap recordings, a few frames each.
for f in "$motion"/hand/*.json; do
    "$seeds" leap "$corpus/leap_json/$(basename "$f")" "$f" 4
done

# Calibrations: what a replay of the small glove take calibrates, whole and gloves only.
"$seeds" calibration "$corpus/calibration_json" "$tmp/gloves.mcap"

# Bone maps.
cat >"$corpus/bonemap_toml/map.toml" <<'TOML'
[bones]
LeftUpperArm = "LeftUpperArm"   # humanoid = character joint
RightHand = ""
[pose]
rest = "auto"
TOML
cat >"$corpus/bonemap_toml/bind.toml" <<'TOML'
[bones]
Hips = "Hips"
[pose]
rest = "bind"
rotations = { Hips = [1.0, 0.0, 0.0, 0.0] }
TOML
# Studio configs: the shipped example and a minimal one.
cp dist/studio.toml "$corpus/studio_toml/example.toml"
printf '[devices]\nexo = "/dev/ttyACM0"\n[sinks.vmc]\nrate = 120\n' >"$corpus/studio_toml/minimal.toml"
for t in "$corpus"/*/; do
    echo "$(basename "$t"): $(find "$t" -type f | wc -l) seeds"
done
