#!/usr/bin/env bash
# check_exports.sh LIB: LIB (libdvanet.so.<major>) exports only the public API. Every defined dynamic
# symbol (nm -D --defined-only, demangled) must be in namespace dvanet:: or be the type information or
# vtable of a dvanet:: class; the SONAME must be libdvanet.so.<major of the file's version>; and the
# public entry points must be there (a library that exports nothing fails too). Exit 0 = pass, 1 = fail.
set -euo pipefail
lib=${1:?usage: check_exports.sh path/to/libdvanet.so.N}
[ -f "$lib" ] || { echo "check_exports: $lib: no such file" >&2; exit 1; }
syms=$(nm -D --defined-only -C "$lib" | sed -E 's/^[0-9a-fA-F]* +[A-Za-z] +//')
[ -n "$syms" ] || { echo "check_exports: $lib exports no symbol at all" >&2; exit 1; }
bad=$(printf '%s\n' "$syms" | grep -Ev '^(dvanet::|typeinfo for dvanet::|typeinfo name for dvanet::|vtable for dvanet::)' || true)
if [ -n "$bad" ]; then
  echo "check_exports: $lib exports $(printf '%s\n' "$bad" | wc -l) symbol(s) outside namespace dvanet::, e.g.:" >&2
  printf '%s\n' "$bad" | sed -n 1,10p >&2
  exit 1
fi
# Internal namespaces must stay hidden even though they are inside dvanet::.
internal=$(printf '%s\n' "$syms" | grep -E 'dvanet::(rt|ops|net|io|eval|cli|detail)::|dvanet::ModelAccess' || true)
if [ -n "$internal" ]; then
  echo "check_exports: $lib exports internal symbols:" >&2
  printf '%s\n' "$internal" | sed -n 1,10p >&2
  exit 1
fi
for want in 'dvanet::version()' 'dvanet::list_devices()' 'dvanet::Model::Model(dvanet::ModelOptions const&)' \
            'dvanet::Model::run(' 'typeinfo for dvanet::InputError' 'typeinfo for dvanet::DeviceError' \
            'dvanet::load_weights(' 'dvanet::metrics::WrdeAccumulator::result() const'; do
  grep -qF -- "$want" <<<"$syms" || { echo "check_exports: $lib does not export $want" >&2; exit 1; }
done
real=$(readlink -f "$lib")
version=${real##*.so.}
soname=$(readelf -d "$lib" | sed -n 's/.*Library soname: \[\(.*\)\]/\1/p')
[ "$soname" = "libdvanet.so.${version%%.*}" ] || { echo "check_exports: $lib has SONAME '$soname', not libdvanet.so.${version%%.*} (file version $version)" >&2; exit 1; }
echo "check_exports: $lib: $(printf '%s\n' "$syms" | wc -l) exported symbols, all dvanet:: public API; SONAME $soname"
