#!/usr/bin/env python3
"""Writes the package's machine-readable debian/copyright (packaging/build-deb.sh).

Stanzas: the project (MIT or Apache-2.0); ONNX Runtime (the wheel's LICENSE, MIT,
Microsoft), whose bundled libraries' notices are shipped beside it as
onnxruntime-ThirdPartyNotices.txt.gz (the wheel's ThirdPartyNotices.txt); with
--nodeset, the OPC Foundation's NodeSet files of OPC 40100-1 in usr/share/dcspose/opcua
(the OPC Foundation MIT License 1.00, its copyright line and text taken from the
NodeSet's own header, checked to be that licence); and every Rust
crate statically linked into the shipped binaries, found with `cargo metadata` from the
lock file (normal and build dependencies of the given packages), each with its version
and licence expression. Every licence a crate needs that offers neither MIT nor
Apache-2.0 gets its full text from that crate's own licence file, or, for one of the
licences Debian ships in /usr/share/common-licenses (MPL-2.0: async-opcua), a pointer
there when the crate has no such file.

Usage: copyright.py [--nodeset NODESET2_XML] ORT_LICENSE PACKAGE... > copyright
"""

import json
import os
import re
import subprocess
import sys

HEADER = """Format: https://www.debian.org/doc/packaging-manuals/copyright-format/1.0/
Upstream-Name: dcspose
Upstream-Contact: dcspose developers
Comment: The binaries in usr/bin are Rust programs; they link the Rust crates listed
 under "Files: usr/bin/*" statically. ONNX Runtime is the prebuilt library from the
 onnxruntime wheel on PyPI; the notices of the third-party code it contains are in
 /usr/share/doc/dcspose/onnxruntime-ThirdPartyNotices.txt.gz.

Files: *
Copyright: dcspose developers
License: MIT or Apache-2.0
"""

MIT = """License: MIT
 Permission is hereby granted, free of charge, to any person obtaining a copy
 of this software and associated documentation files (the "Software"), to deal
 in the Software without restriction, including without limitation the rights
 to use, copy, modify, merge, publish, distribute, sublicense, and/or sell
 copies of the Software, and to permit persons to whom the Software is
 furnished to do so, subject to the following conditions:
 .
 The above copyright notice and this permission notice shall be included in all
 copies or substantial portions of the Software.
 .
 THE SOFTWARE IS PROVIDED "AS IS", WITHOUT WARRANTY OF ANY KIND, EXPRESS OR
 IMPLIED, INCLUDING BUT NOT LIMITED TO THE WARRANTIES OF MERCHANTABILITY,
 FITNESS FOR A PARTICULAR PURPOSE AND NONINFRINGEMENT. IN NO EVENT SHALL THE
 AUTHORS OR COPYRIGHT HOLDERS BE LIABLE FOR ANY CLAIM, DAMAGES OR OTHER
 LIABILITY, WHETHER IN AN ACTION OF CONTRACT, TORT OR OTHERWISE, ARISING FROM,
 OUT OF OR IN CONNECTION WITH THE SOFTWARE OR THE USE OR OTHER DEALINGS IN THE
 SOFTWARE.
"""

APACHE = """License: Apache-2.0
 Licensed under the Apache License, Version 2.0 (the "License"); you may not use
 this software except in compliance with the License. You may obtain a copy of
 the License at http://www.apache.org/licenses/LICENSE-2.0
 .
 On Debian systems, the full text of the Apache License, Version 2.0 is in
 /usr/share/common-licenses/Apache-2.0.
"""


# Licences Debian ships in /usr/share/common-licenses: a crate needing one of these (and
# shipping no file of it, as async-opcua does not for MPL-2.0) is pointed there.
COMMON = {"MPL-2.0"}


def common_licence(name):
    return (f"License: {name}\n On Debian systems, the full text of the {name} licence is in\n"
            f" /usr/share/common-licenses/{name}.\n")


def para(text):
    """A licence text as a copyright-file paragraph (indented, blank lines as ' .')."""
    out = []
    for line in text.strip("\n").splitlines():
        line = line.rstrip()
        out.append(" ." if not line.strip() else " " + line)
    return "\n".join(out)


def licence_file(manifest_dir, name):
    """The crate's own file for licence `name` (LICENSE-ISC, LICENSE-ZLIB, COPYING ...)."""
    files = sorted(os.listdir(manifest_dir))
    key = name.split("-")[0].lower()
    for f in files:
        if f.upper().startswith(("LICENSE", "LICENCE", "COPYING")) and key in f.lower():
            return os.path.join(manifest_dir, f)
    for f in files:
        if f.upper() in ("LICENSE", "LICENSE.MD", "LICENSE.TXT", "COPYING"):
            return os.path.join(manifest_dir, f)
    return None


def nodeset_stanza(path):
    """The stanza of the OPC Foundation's NodeSet files, from the XML's licence header."""
    with open(path, encoding="utf-8") as fh:
        head = fh.read(8192)
    m = re.search(r"<!--(.*?)-->", head, re.S)
    text = m.group(1) if m else ""
    lines = [re.sub(r"^\s*\* ?", "", l).rstrip() for l in text.splitlines()]
    body = "\n".join(lines).strip("\n")
    who = re.search(r"Copyright \(c\) ([0-9-]+ The OPC Foundation, Inc\.)", body)
    if not who or "OPC Foundation MIT License 1.00" not in body or "Permission is hereby granted" not in body:
        sys.exit(f"copyright.py: {path}'s header is not the OPC Foundation MIT License 1.00: update this script")
    licence = body[body.index("OPC Foundation MIT License 1.00"):]
    return ("Files: usr/share/dcspose/opcua/*\nCopyright: " + who.group(1) + "\n"
            "License: MIT-OPC-Foundation\nComment: The information model of OPC 40100-1 (OPC UA "
            "for Machine Vision), the\n OPC Foundation's published NodeSet2 and NodeIds files, "
            "unchanged; dcspose-opcua\n loads the NodeSet at start.\n\n"
            "License: MIT-OPC-Foundation\n" + para(licence) + "\n")


def main():
    args = sys.argv[1:]
    nodeset = None
    if args[:1] == ["--nodeset"] and len(args) > 1:
        nodeset, args = args[1], args[2:]
    if len(args) < 2:
        sys.exit(__doc__)
    ort_license, roots = args[0], set(args[1:])
    # Only this platform's dependency graph: the crates of other targets (Android,
    # Windows) are not linked, and their sources need not be on this machine.
    host = next(l.split(": ", 1)[1] for l in subprocess.check_output(
        ["rustc", "-vV"], text=True).splitlines() if l.startswith("host: "))
    meta = json.loads(subprocess.check_output(
        ["cargo", "metadata", "--format-version", "1", "--locked", "--offline",
         "--filter-platform", host]))
    pkgs = {p["id"]: p for p in meta["packages"]}
    nodes = {n["id"]: n for n in meta["resolve"]["nodes"]}
    todo = [i for i, p in pkgs.items() if p["name"] in roots]
    if len(todo) != len(roots):
        sys.exit(f"copyright.py: packages not in the workspace: {roots - {pkgs[i]['name'] for i in todo}}")
    seen = set()
    while todo:
        i = todo.pop()
        if i in seen:
            continue
        seen.add(i)
        for d in nodes[i]["deps"]:
            if any(k["kind"] in (None, "build") for k in d["dep_kinds"]):
                todo.append(d["pkg"])
    # Every linked crate that is not ours: the registry's, and a vendored (patched) copy.
    members = set(meta["workspace_members"])
    crates = sorted((pkgs[i] for i in seen if i not in members), key=lambda p: (p["name"], p["version"]))
    extra = {}  # licence name -> (crate, file) for crates without an MIT/Apache option
    lines = []
    for p in crates:
        lic = (p.get("license") or "").replace("/", " OR ")
        vendored = "" if p["source"] else " (vendored and patched: vendor/README.md)"
        lines.append(f" {p['name']} {p['version']}: {lic or 'see its licence file'}{vendored}")
        options = [o.strip(" ()") for o in lic.split(" OR ")]
        if any(o in ("MIT", "Apache-2.0") for o in options) and " AND " not in lic:
            continue
        for part in lic.replace("(", " ").replace(")", " ").replace(" OR ", " AND ").split(" AND "):
            name = part.strip()
            if name and name not in ("MIT", "Apache-2.0") and name not in extra:
                f = licence_file(os.path.dirname(p["manifest_path"]), name)
                if f is None and name in COMMON:
                    extra[name] = (p, None)
                    continue
                if f is None:
                    sys.exit(f"copyright.py: no {name} licence file in {p['name']} {p['version']}")
                extra[name] = (p, f)
    out = [HEADER]
    out.append("Files: usr/lib/dcspose/libonnxruntime.so.*\nCopyright: Microsoft Corporation\n"
               "License: MIT\nComment: ONNX Runtime, the library of the onnxruntime wheel "
               "(its LICENSE\n follows as the MIT text). Its bundled third-party libraries "
               "and their licences:\n /usr/share/doc/dcspose/onnxruntime-ThirdPartyNotices.txt.gz.\n")
    names = ", and ".join(["MIT or Apache-2.0"] + sorted(extra))
    out.append("Files: usr/bin/*\nCopyright: the authors of each crate below (see each crate's "
               "own files)\nLicense: " + names + "\nComment: Rust crates linked "
               "statically into the binaries, with their licence expressions; a\n crate "
               "offering MIT or Apache-2.0 is used under either.\n"
               + "\n".join(lines) + "\n")
    with open(ort_license, encoding="utf-8") as fh:
        ort = fh.read()
    if "MIT License" not in ort:
        sys.exit("copyright.py: the ONNX Runtime LICENSE is not the MIT licence any more: update this script")
    if nodeset:
        out.append(nodeset_stanza(nodeset))
    out.append(MIT)
    out.append(APACHE)
    for name, (p, f) in sorted(extra.items()):
        if f is None:
            out.append(common_licence(name))
            continue
        with open(f, encoding="utf-8", errors="replace") as fh:
            out.append(f"License: {name}\n Text from {p['name']} {p['version']}, "
                       f"{os.path.basename(f)}:\n .\n{para(fh.read())}\n")
    sys.stdout.write("\n".join(out))


if __name__ == "__main__":
    main()
