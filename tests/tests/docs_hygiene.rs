//! The product speaks of itself, never of how it was made: the README, `docs/` and the comments
//! of the Rust sources carry no tracker numbers, no revision hashes and no words about the
//! project's own history (that is `CHANGELOG.md`'s, which is exempt). And every relative link
//! of the README and `docs/` leads to a file that exists, and its `#anchor` to a heading there.
//!
//! The matchers are tested on planted strings below, so that a pattern that matches nothing
//! cannot pass for a clean tree.

use std::path::{Path, PathBuf};

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ is in the workspace")
        .to_path_buf()
}

// ---------------------------------------------------------------------------------------------
// The matchers.

/// Phrases that tell the project's history, matched as whole words, case-insensitive.
const HISTORY_PHRASES: [&str; 5] = [
    "until now",
    "since this change",
    "session",
    "sessions",
    "round of",
];

/// Words after which a number is a tracker's ("issue 12", "issue #12").
const TRACKER_WORDS: [&str; 2] = ["issue", "ticket"];

/// Words after which a `#`-number is a tracker's ("issues #3", "PR #7"; "issues 4 frames" is not).
const TRACKER_WORDS_HASH: [&str; 3] = ["issues", "pr", "tickets"];

/// Words after which a hexadecimal word is a revision.
const REVISION_WORDS: [&str; 4] = ["commit", "commits", "revision", "sha"];

/// The text split into words: runs of ASCII letters, digits, `#` and `_`, lowercased.
fn words(text: &str) -> Vec<String> {
    text.split(|c: char| !(c.is_ascii_alphanumeric() || c == '#' || c == '_'))
        .filter(|w| !w.is_empty())
        .map(str::to_ascii_lowercase)
        .collect()
}

/// Whether `phrase` occurs in `text` as whole words (case-insensitive).
fn has_phrase(text: &str, phrase: &str) -> bool {
    let text = words(text);
    let phrase = words(phrase);
    text.windows(phrase.len()).any(|w| w == phrase.as_slice())
}

/// A tracker reference: "issue #12", "issue 12", "issues #3", "PR #7".
fn tracker_reference(text: &str) -> Option<String> {
    let w = words(text);
    w.windows(2).find_map(|pair| {
        let hashed = pair[1].strip_prefix('#');
        let number = hashed.unwrap_or(&pair[1]);
        let word = pair[0].as_str();
        (TRACKER_WORDS.contains(&word) || (hashed.is_some() && TRACKER_WORDS_HASH.contains(&word)))
            .then_some(())
            .filter(|()| !number.is_empty() && number.chars().all(|c| c.is_ascii_digit()))
            .map(|()| format!("{} {}", pair[0], pair[1]))
    })
}

/// A revision hash after a word that names one: "commit 3fa9c01", "revision 968b777e…".
fn revision_reference(text: &str) -> Option<String> {
    let w = words(text);
    w.windows(2).find_map(|pair| {
        let hash = &pair[1];
        (REVISION_WORDS.contains(&pair[0].as_str())
            && (7..=40).contains(&hash.len())
            && hash.chars().all(|c| c.is_ascii_hexdigit())
            && hash.chars().any(|c| c.is_ascii_digit()))
        .then(|| format!("{} {}", pair[0], pair[1]))
    })
}

/// What in `text` tells history, if anything.
fn history_in(text: &str) -> Option<String> {
    HISTORY_PHRASES
        .iter()
        .find(|p| has_phrase(text, p))
        .map(|p| format!("\"{p}\""))
        .or_else(|| tracker_reference(text))
        .or_else(|| revision_reference(text))
}

/// The comments of a Rust source, each with its line number: the text after `//` (line, doc
/// and inner doc comments) and inside `/* */`. A `//` inside a string literal counts too,
/// which errs on the side of scanning.
fn rust_comments(source: &str) -> Vec<(usize, String)> {
    let mut comments = Vec::new();
    let mut in_block = false;
    for (i, line) in source.lines().enumerate() {
        let mut rest = line;
        loop {
            if in_block {
                match rest.find("*/") {
                    Some(end) => {
                        comments.push((i + 1, rest[..end].to_string()));
                        rest = &rest[end + 2..];
                        in_block = false;
                    }
                    None => {
                        comments.push((i + 1, rest.to_string()));
                        break;
                    }
                }
            } else {
                let line_comment = rest.find("//");
                let block = rest.find("/*");
                match (line_comment, block) {
                    (Some(l), b) if b.is_none_or(|b| l < b) => {
                        comments.push((i + 1, rest[l + 2..].to_string()));
                        break;
                    }
                    (_, Some(b)) => {
                        rest = &rest[b + 2..];
                        in_block = true;
                    }
                    _ => break,
                }
            }
        }
    }
    comments
}

// ---------------------------------------------------------------------------------------------
// The files.

fn walk(dir: &Path, ext: &str, found: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<_> = entries.flatten().map(|e| e.path()).collect();
    entries.sort();
    for path in entries {
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if path.is_dir() {
            // Build output, fuzz corpora and artefacts, hidden folders.
            if !(name.starts_with('.')
                || name == "target"
                || name == "corpus"
                || name == "artifacts")
            {
                walk(&path, ext, found);
            }
        } else if name.ends_with(ext) {
            found.push(path);
        }
    }
}

/// README.md and every Markdown page under docs/.
fn markdown_pages(root: &Path) -> Vec<PathBuf> {
    let mut pages = vec![root.join("README.md")];
    walk(&root.join("docs"), ".md", &mut pages);
    pages
}

/// Every Rust source of the product and its tests, but this file (which names the patterns).
fn rust_sources(root: &Path) -> Vec<PathBuf> {
    let mut sources = Vec::new();
    for dir in ["hal", "firmware", "host-sim", "tests"] {
        walk(&root.join(dir), ".rs", &mut sources);
    }
    sources.retain(|p| !p.ends_with("tests/tests/docs_hygiene.rs"));
    sources
}

fn shown(root: &Path, path: &Path) -> String {
    path.strip_prefix(root)
        .unwrap_or(path)
        .display()
        .to_string()
}

#[test]
fn no_page_or_comment_tells_history() {
    let root = workspace_root();
    let mut found = Vec::new();
    for page in markdown_pages(&root) {
        let text = std::fs::read_to_string(&page).expect("a page");
        for (i, line) in text.lines().enumerate() {
            if let Some(what) = history_in(line) {
                found.push(format!("{}:{}: {what}", shown(&root, &page), i + 1));
            }
        }
    }
    let sources = rust_sources(&root);
    assert!(sources.len() > 50, "found only {} sources", sources.len());
    for source in sources {
        let text = std::fs::read_to_string(&source).expect("a source");
        for (line, comment) in rust_comments(&text) {
            if let Some(what) = history_in(&comment) {
                found.push(format!("{}:{line}: {what}", shown(&root, &source)));
            }
        }
    }
    assert!(
        found.is_empty(),
        "history in the product (it belongs in CHANGELOG.md; say what the product does):\n{}",
        found.join("\n")
    );
}

// ---------------------------------------------------------------------------------------------
// Links.

/// The links of a Markdown text, `[text](target)`, outside code blocks and code spans.
fn links(markdown: &str) -> Vec<(usize, String)> {
    let mut found = Vec::new();
    let mut fenced = false;
    for (i, line) in markdown.lines().enumerate() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            continue;
        }
        // Drop code spans: every other backtick-delimited part.
        let prose: String = line
            .split('`')
            .enumerate()
            .filter(|(k, _)| k % 2 == 0)
            .map(|(_, part)| part)
            .collect::<Vec<_>>()
            .join(" ");
        let mut rest = prose.as_str();
        while let Some(start) = rest.find("](") {
            let after = &rest[start + 2..];
            match after.find(')') {
                Some(end) => {
                    let target = after[..end].split_whitespace().next().unwrap_or("");
                    found.push((i + 1, target.to_string()));
                    rest = &after[end + 1..];
                }
                None => break,
            }
        }
    }
    found
}

/// GitHub's anchor of a heading: lowercase, punctuation dropped, spaces to hyphens.
fn anchor_of(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || *c == ' ' || *c == '-' || *c == '_')
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// The anchors of a Markdown text's headings (outside code blocks).
fn anchors(markdown: &str) -> Vec<String> {
    let mut fenced = false;
    let mut found = Vec::new();
    for line in markdown.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
        } else if !fenced && line.starts_with('#') {
            found.push(anchor_of(line.trim_start_matches('#')));
        }
    }
    found
}

#[test]
fn every_relative_link_leads_somewhere() {
    let root = workspace_root();
    let mut broken = Vec::new();
    for page in markdown_pages(&root) {
        let text = std::fs::read_to_string(&page).expect("a page");
        for (line, target) in links(&text) {
            if target.contains("://") || target.starts_with("mailto:") {
                continue;
            }
            let (path, anchor) = match target.split_once('#') {
                Some((path, anchor)) => (path, Some(anchor)),
                None => (target.as_str(), None),
            };
            let file = if path.is_empty() {
                page.clone()
            } else {
                page.parent().expect("a folder").join(path)
            };
            let at = format!("{}:{line}: ({target})", shown(&root, &page));
            if !file.exists() {
                broken.push(format!("{at}: no such file"));
                continue;
            }
            if let Some(anchor) = anchor
                && file.extension().is_some_and(|e| e == "md")
            {
                let headings = anchors(&std::fs::read_to_string(&file).unwrap_or_default());
                if !headings.iter().any(|h| h == anchor) {
                    broken.push(format!("{at}: no heading with anchor #{anchor}"));
                }
            }
        }
    }
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

// ---------------------------------------------------------------------------------------------
// The matchers on planted strings.

#[test]
fn the_matchers_find_planted_history() {
    for planted in [
        "as fixed in issue #42, the gate latches",
        "see Issue 7 for why",
        "(PR #120)",
        "reverted by commit 3fa9c01",
        "the revision 968b777e2d1c0b5a4f3e2d1c0b5a4f3e2d1c0b5a",
        "Until now the runner dropped it",
        "since this change the blob is checked",
        "measured in this session",
        "after a second round of tuning",
        "// a comment: last Session's numbers",
    ] {
        assert!(history_in(planted).is_some(), "missed: {planted}");
    }
}

#[test]
fn the_matchers_pass_legitimate_text() {
    for text in [
        "no ground of a sweep of stiffness",
        "on the ground of each trial",
        "issues a COMMAND every tick",
        "the drive issues 4 frames",
        "commit the torque (commits 12 frames)",
        "the blob's CRC-32C 0x1EDC6F41",
        "seed 1 of the default run, 150 trials",
        "until the next trial; now the robot",
        "0x0F3 is its master id",
        "a fingerprint deadbeef1234",
        "the Poincaré section, 20 seeds",
    ] {
        assert_eq!(history_in(text), None, "false positive: {text}");
    }
}

#[test]
fn comments_are_found_and_code_is_not() {
    let source =
        "let a = 1; // issue #3\n/* until\nnow */ let b = \"session\";\n/// doc\nfn f() {}\n";
    let comments = rust_comments(source);
    assert_eq!(comments[0], (1, " issue #3".to_string()));
    assert!(comments.iter().any(|(l, c)| *l == 2 && c == " until"));
    assert!(comments.iter().any(|(l, c)| *l == 3 && c == "now "));
    assert!(comments.iter().any(|(l, c)| *l == 4 && c == "/ doc"));
    assert!(!comments.iter().any(|(_, c)| c.contains("session")));
    // A phrase broken over two comment lines is not joined; each line is checked alone.
    assert!(history_in(" issue #3").is_some());
}

#[test]
fn links_and_anchors_are_read_as_github_does() {
    let page =
        "See [the bus](docs/protocol.md#the-bus) and `[not](a-link.md)`.\n```\n[x](y.md)\n```\n";
    assert_eq!(links(page), [(1, "docs/protocol.md#the-bus".to_string())]);
    assert_eq!(
        anchor_of(" Departures from the paper's printed numbers"),
        "departures-from-the-papers-printed-numbers"
    );
    assert_eq!(
        anchor_of("Trials, start-up and stopping"),
        "trials-start-up-and-stopping"
    );
    assert_eq!(
        anchors("# A\n```\n# not a heading\n```\n## B c\n"),
        ["a", "b-c"]
    );
}
