//! Guards the dependency rule of ARCHITECTURE.md inside each crate: no import cycle between
//! modules. Every crate's module tree is read from its root by following `mod` items (so the
//! tree is the compiler's, not a guess from file names); every path a module names (`use` items
//! and paths in code) that resolves to another module of the same crate is an edge. An edge
//! between two modules counts between their ancestors that are siblings, so `a::x → b::y` is the
//! edge `a → b`; at every level the siblings' graph must be acyclic.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use syn::visit::Visit;

type ModPath = Vec<String>;

struct Crate {
    name: &'static str,
    /// Module path → where it was declared (for messages).
    modules: BTreeMap<ModPath, PathBuf>,
    /// (from, to) → one place that makes the edge.
    edges: BTreeMap<(ModPath, ModPath), String>,
}

/// Parses `file` as module `path`, following its `mod` items; returns the syntax of every module
/// (inline modules share their file's).
fn load(file: &Path, path: ModPath, dir: &Path, out: &mut Vec<(ModPath, PathBuf, syn::File)>) {
    let text = std::fs::read_to_string(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    let ast = syn::parse_file(&text).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    for item in &ast.items {
        walk_mod_decl(item, &path, dir, file, out);
    }
    out.push((path, file.to_path_buf(), ast));
}

fn walk_mod_decl(
    item: &syn::Item,
    path: &ModPath,
    dir: &Path,
    file: &Path,
    out: &mut Vec<(ModPath, PathBuf, syn::File)>,
) {
    let syn::Item::Mod(m) = item else { return };
    let name = m.ident.to_string();
    let mut child = path.clone();
    child.push(name.clone());
    match &m.content {
        // Inline module: its items are visited with the file; declare nested file modules.
        Some((_, items)) => {
            for it in items {
                walk_mod_decl(it, &child, &dir.join(&name), file, out);
            }
            out.push((
                child,
                file.to_path_buf(),
                syn::File {
                    shebang: None,
                    attrs: vec![],
                    items: vec![],
                },
            ));
        }
        None => {
            let flat = dir.join(format!("{name}.rs"));
            let nested = dir.join(&name).join("mod.rs");
            let (f, d) = if flat.exists() {
                (flat, dir.join(&name))
            } else if nested.exists() {
                (nested, dir.join(&name))
            } else {
                panic!("{}: module {name}: no file", file.display())
            };
            load(&f, child, &d, out);
        }
    }
}

/// Collects the paths named inside one module (not inside its inline child modules, which are
/// visited as modules of their own).
struct Paths {
    module: ModPath,
    found: Vec<(ModPath, Vec<String>)>,
    depth: usize,
}

impl<'a> Visit<'a> for Paths {
    fn visit_item_mod(&mut self, m: &'a syn::ItemMod) {
        if let Some((_, items)) = &m.content {
            self.module.push(m.ident.to_string());
            self.depth += 1;
            for it in items {
                self.visit_item(it);
            }
            self.depth -= 1;
            self.module.pop();
        }
    }
    fn visit_path(&mut self, p: &'a syn::Path) {
        let segs: Vec<String> = p.segments.iter().map(|s| s.ident.to_string()).collect();
        self.found.push((self.module.clone(), segs));
        syn::visit::visit_path(self, p);
    }
    fn visit_item_use(&mut self, u: &'a syn::ItemUse) {
        let mut prefix = Vec::new();
        use_tree(&u.tree, &mut prefix, &mut |segs| {
            self.found.push((self.module.clone(), segs))
        });
    }
}

fn use_tree(t: &syn::UseTree, prefix: &mut Vec<String>, f: &mut impl FnMut(Vec<String>)) {
    match t {
        syn::UseTree::Path(p) => {
            prefix.push(p.ident.to_string());
            use_tree(&p.tree, prefix, f);
            prefix.pop();
        }
        syn::UseTree::Name(n) => {
            let mut v = prefix.clone();
            v.push(n.ident.to_string());
            f(v)
        }
        syn::UseTree::Rename(r) => {
            let mut v = prefix.clone();
            v.push(r.ident.to_string());
            f(v)
        }
        syn::UseTree::Glob(_) => f(prefix.clone()),
        syn::UseTree::Group(g) => {
            for t in &g.items {
                use_tree(t, prefix, f);
            }
        }
    }
}

impl Crate {
    fn read(name: &'static str, root: &Path) -> Self {
        let mut parsed = Vec::new();
        let dir = root.parent().map(Path::to_path_buf).unwrap_or_default();
        load(root, Vec::new(), &dir, &mut parsed);
        let modules: BTreeMap<ModPath, PathBuf> = parsed
            .iter()
            .map(|(p, f, _)| (p.clone(), f.clone()))
            .collect();
        let mut c = Crate {
            name,
            modules,
            edges: BTreeMap::new(),
        };
        for (path, file, ast) in &parsed {
            let mut v = Paths {
                module: path.clone(),
                found: Vec::new(),
                depth: 0,
            };
            v.visit_file(ast);
            for (from, segs) in v.found {
                if let Some(to) = c.resolve(&from, &segs) {
                    c.edges
                        .entry((from, to))
                        .or_insert_with(|| format!("{} ({})", file.display(), segs.join("::")));
                }
            }
        }
        c
    }

    /// The module of this crate a path names, if any: the longest prefix that is a module.
    fn resolve(&self, from: &ModPath, segs: &[String]) -> Option<ModPath> {
        let mut base: ModPath;
        let mut rest = segs;
        match segs.first().map(String::as_str) {
            Some("crate") => {
                base = Vec::new();
                rest = &segs[1..];
            }
            Some("self") => {
                base = from.clone();
                rest = &segs[1..];
            }
            Some("super") => {
                base = from.clone();
                while rest.first().is_some_and(|s| s == "super") {
                    base.pop();
                    rest = &rest[1..];
                }
            }
            Some(first) => {
                // A relative path through a child module of the current one.
                let mut child = from.clone();
                child.push(first.to_string());
                if !self.modules.contains_key(&child) {
                    return None;
                }
                base = from.clone();
            }
            None => return None,
        }
        for s in rest {
            let mut next = base.clone();
            next.push(s.clone());
            if self.modules.contains_key(&next) {
                base = next;
            } else {
                break;
            }
        }
        Some(base)
    }

    /// Edges between siblings: for every edge, the children of the common ancestor on each side.
    fn sibling_edges(&self) -> BTreeMap<ModPath, BTreeMap<(String, String), String>> {
        let mut out: BTreeMap<ModPath, BTreeMap<(String, String), String>> = BTreeMap::new();
        for ((from, to), at) in &self.edges {
            let common = from.iter().zip(to).take_while(|(a, b)| a == b).count();
            if common == from.len() || common == to.len() {
                continue; // a module and its ancestor or descendant
            }
            out.entry(from[..common].to_vec())
                .or_default()
                .entry((from[common].clone(), to[common].clone()))
                .or_insert_with(|| at.clone());
        }
        out
    }

    /// Every cycle among siblings, as "parent: a → b → a (where)".
    fn cycles(&self) -> Vec<String> {
        let mut found = Vec::new();
        for (parent, edges) in self.sibling_edges() {
            let nodes: BTreeSet<&String> = edges.keys().flat_map(|(a, b)| [a, b]).collect();
            for start in &nodes {
                if let Some(path) = cycle_from(start, &edges) {
                    let mut names = path.clone();
                    names.sort();
                    let key = names.join(",");
                    let text = describe(self.name, &parent, &path, &edges);
                    if !found.iter().any(|(k, _)| *k == key) {
                        found.push((key, text));
                    }
                }
            }
        }
        found.into_iter().map(|(_, t)| t).collect()
    }
}

/// A cycle through `start`, if there is one (depth-first search).
fn cycle_from(start: &str, edges: &BTreeMap<(String, String), String>) -> Option<Vec<String>> {
    fn dfs(
        at: &str,
        start: &str,
        edges: &BTreeMap<(String, String), String>,
        path: &mut Vec<String>,
        seen: &mut BTreeSet<String>,
    ) -> bool {
        for (a, b) in edges.keys() {
            if a != at {
                continue;
            }
            if b == start {
                return true;
            }
            if seen.insert(b.clone()) {
                path.push(b.clone());
                if dfs(b, start, edges, path, seen) {
                    return true;
                }
                path.pop();
            }
        }
        false
    }
    let mut path = vec![start.to_string()];
    let mut seen = BTreeSet::from([start.to_string()]);
    dfs(start, start, edges, &mut path, &mut seen).then_some(path)
}

fn describe(
    krate: &str,
    parent: &ModPath,
    path: &[String],
    edges: &BTreeMap<(String, String), String>,
) -> String {
    let at = if parent.is_empty() {
        krate.to_string()
    } else {
        format!("{krate}::{}", parent.join("::"))
    };
    let steps: Vec<String> = path
        .iter()
        .zip(path.iter().cycle().skip(1))
        .map(|(a, b)| format!("{a} → {b} at {}", edges[&(a.clone(), b.clone())]))
        .collect();
    format!("{at}: {}", steps.join("; "))
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn crates() -> Vec<Crate> {
    let r = repo();
    vec![
        Crate::read("filmcd (lib)", &r.join("src/lib.rs")),
        Crate::read("filmcd (bin)", &r.join("src/main.rs")),
        Crate::read("filmcd-core", &r.join("crates/core/src/lib.rs")),
        Crate::read("filmcd-plant (lib)", &r.join("hil/src/lib.rs")),
        Crate::read("filmcd-plant (bin)", &r.join("hil/src/main.rs")),
    ]
}

#[test]
fn no_import_cycle_between_modules_of_any_crate() {
    let cycles: Vec<String> = crates().iter().flat_map(Crate::cycles).collect();
    assert!(
        cycles.is_empty(),
        "import cycles (break them by moving the shared item down, see ARCHITECTURE.md):\n{}",
        cycles.join("\n")
    );
}

/// The check must see real edges, or it would pass on an empty graph.
#[test]
fn module_graph_sees_the_runtime_layers_and_a_planted_cycle() {
    let c = crates();
    let lib = &c[0];
    let edge = |a: &str, b: &str| {
        lib.edges.keys().any(|(f, t)| {
            f.first().map(String::as_str) == Some(a) && t.first().map(String::as_str) == Some(b)
        })
    };
    assert!(edge("tasks", "scheduler"), "tasks → scheduler not seen");
    assert!(
        edge("control_socket", "config"),
        "control_socket → config not seen"
    );
    assert!(
        lib.modules
            .contains_key(&vec!["can".to_string(), "writer".to_string()])
    );
    let mut planted = Crate {
        name: "planted",
        modules: lib.modules.clone(),
        edges: lib.edges.clone(),
    };
    planted.edges.insert(
        (vec!["config".into()], vec!["tasks".into()]),
        "planted".into(),
    );
    let cycles = planted.cycles();
    assert!(
        cycles.iter().any(|c| c.contains("config → tasks")),
        "a planted config → tasks edge must close a cycle: {cycles:?}"
    );
}

/// What a top-level module may import of its own crate: only the listed modules, or anything
/// but the listed ones.
enum Rule {
    Only(&'static [&'static str]),
    Not(&'static [&'static str]),
}

impl Rule {
    fn forbids(&self, target: &str) -> bool {
        match self {
            Rule::Only(allowed) => !allowed.contains(&target),
            Rule::Not(forbidden) => forbidden.contains(&target),
        }
    }
}

/// The "must not import" column of ARCHITECTURE.md's module map, for the top-level modules.
const RULES: &[(&str, &str, Rule)] = &[
    ("filmcd (lib)", "ids", Rule::Only(&[])),
    ("filmcd (lib)", "shm", Rule::Only(&["ids"])),
    ("filmcd (lib)", "clock", Rule::Only(&[])),
    ("filmcd (lib)", "identity", Rule::Only(&[])),
    ("filmcd (lib)", "stats", Rule::Only(&["shm"])),
    (
        "filmcd (lib)",
        "alarm",
        Rule::Not(&["control_socket", "tasks", "runtime"]),
    ),
    (
        "filmcd (lib)",
        "config",
        Rule::Not(&["can", "tasks", "control_socket", "runtime"]),
    ),
    ("filmcd (lib)", "persist", Rule::Not(&["control_socket"])),
    ("filmcd (lib)", "ipc", Rule::Not(&["config", "tasks"])),
    ("filmcd (lib)", "can", Rule::Not(&["tasks", "runtime"])),
    (
        "filmcd (lib)",
        "scheduler",
        Rule::Not(&["tasks", "runtime"]),
    ),
    ("filmcd (lib)", "record", Rule::Not(&["tasks", "runtime"])),
    (
        "filmcd (lib)",
        "tasks",
        Rule::Not(&["config", "runtime", "control_socket"]),
    ),
    (
        "filmcd (lib)",
        "lockstep",
        Rule::Not(&["runtime", "control_socket"]),
    ),
    ("filmcd (lib)", "monitor", Rule::Not(&["tasks", "runtime"])),
    (
        "filmcd (lib)",
        "historian",
        Rule::Not(&["tasks", "runtime", "scheduler", "control_socket", "hmi"]),
    ),
    (
        "filmcd (lib)",
        "control_socket",
        Rule::Not(&["tasks", "runtime", "scheduler"]),
    ),
    ("filmcd (lib)", "runtime", Rule::Not(&["control_socket"])),
    // They meet the cycle only through the control socket's gateway.
    (
        "filmcd (lib)",
        "hmi",
        Rule::Not(&["tasks", "runtime", "scheduler", "ipc"]),
    ),
    (
        "filmcd (lib)",
        "sparkplug",
        Rule::Not(&["tasks", "runtime", "scheduler", "ipc", "historian", "hmi"]),
    ),
    (
        "filmcd (lib)",
        "opcua",
        Rule::Not(&[
            "tasks",
            "runtime",
            "scheduler",
            "ipc",
            "historian",
            "hmi",
            "sparkplug",
        ]),
    ),
    ("filmcd-core", "response", Rule::Only(&[])),
    ("filmcd-core", "zone", Rule::Only(&[])),
    ("filmcd-core", "wire", Rule::Only(&[])),
    (
        "filmcd-core",
        "control",
        Rule::Not(&["ident", "model", "wire"]),
    ),
    ("filmcd-core", "model", Rule::Not(&["ident"])),
    (
        "filmcd-core",
        "lanemap",
        Rule::Not(&["control", "model", "ident"]),
    ),
    ("filmcd-core", "truth", Rule::Not(&["control", "ident"])),
    ("filmcd-core", "optim", Rule::Only(&[])),
    (
        "filmcd-core",
        "fdd",
        Rule::Not(&["control", "lanemap", "wire", "truth", "zone"]),
    ),
];

#[test]
fn modules_import_nothing_architecture_md_forbids_them() {
    let crates = crates();
    let mut broken = Vec::new();
    for (krate, module, rule) in RULES {
        let c = crates
            .iter()
            .find(|c| c.name == *krate)
            .unwrap_or_else(|| panic!("no crate {krate}"));
        assert!(
            c.modules.contains_key(&vec![module.to_string()]),
            "{krate} has no module {module}: keep ARCHITECTURE.md and this table current"
        );
        for ((from, to), at) in &c.edges {
            let (Some(f), Some(t)) = (from.first(), to.first()) else {
                continue;
            };
            if f == module && t != module && rule.forbids(t) {
                broken.push(format!("{krate}: {module} → {t} at {at}"));
            }
        }
    }
    assert!(
        broken.is_empty(),
        "forbidden imports:\n{}",
        broken.join("\n")
    );
}

#[test]
fn a_forbidden_import_is_reported() {
    assert!(Rule::Only(&["shm"]).forbids("config"));
    assert!(!Rule::Only(&["shm"]).forbids("shm"));
    assert!(Rule::Not(&["tasks"]).forbids("tasks"));
    assert!(!Rule::Not(&["tasks"]).forbids("ipc"));
}
