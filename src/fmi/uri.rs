//! `fmuResourceLocation` -> resources directory, leniently.

use std::ffi::OsString;
use std::os::unix::ffi::OsStringExt;
use std::path::PathBuf;

/// Parse a resource location into a local directory.
///
/// Accepts `file:///p`, `file:/p`, `file://localhost/p` (scheme
/// case-insensitive), with or without trailing `/`, percent-encoded (`%20`),
/// and, leniently, a plain absolute path `/p`. Rejects other schemes, remote
/// hosts, relative paths and malformed `%` escapes, with a message saying
/// what was expected.
pub fn resource_dir(uri: &str) -> Result<PathBuf, String> {
    let expected = "expected a file URI like file:///path/to/resources";
    let path = if uri.len() >= 5 && uri[..5].eq_ignore_ascii_case("file:") {
        let rest = &uri[5..];
        if let Some(after) = rest.strip_prefix("//") {
            // authority form: file://host/path
            let slash = after
                .find('/')
                .ok_or_else(|| format!("{expected} but was {uri:?} (no path)"))?;
            let host = &after[..slash];
            if !(host.is_empty() || host.eq_ignore_ascii_case("localhost")) {
                return Err(format!(
                    "{expected} but was {uri:?} (remote host {host:?} is not supported)"
                ));
            }
            &after[slash..]
        } else if rest.starts_with('/') {
            rest
        } else {
            return Err(format!("{expected} but was {uri:?} (not an absolute path)"));
        }
    } else if uri.starts_with('/') {
        uri
    } else {
        return Err(format!("{expected} but was {uri:?}"));
    };
    let bytes = percent_decode(path).map_err(|e| format!("{expected} but was {uri:?} ({e})"))?;
    let mut p = PathBuf::from(OsString::from_vec(bytes));
    // drop trailing slashes (PathBuf ignores them for joining anyway)
    if p.as_os_str().len() > 1 {
        p = p.components().collect();
    }
    Ok(p)
}

fn percent_decode(s: &str) -> Result<Vec<u8>, String> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = b
                .get(i + 1..i + 3)
                .and_then(|h| std::str::from_utf8(h).ok())
                .and_then(|h| u8::from_str_radix(h, 16).ok())
                .ok_or_else(|| format!("bad percent escape at byte {i}"))?;
            out.push(hex);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn all_file_uri_spellings_give_the_same_directory() {
        for uri in [
            "file:///tmp/my%20fmu/resources",
            "file:///tmp/my%20fmu/resources/",
            "file:/tmp/my%20fmu/resources",
            "file://localhost/tmp/my%20fmu/resources/",
            "FILE:///tmp/my%20fmu/resources",
            "/tmp/my fmu/resources",
        ] {
            assert_eq!(
                resource_dir(uri).unwrap(),
                Path::new("/tmp/my fmu/resources"),
                "{uri}"
            );
        }
    }

    #[test]
    fn remote_relative_and_malformed_uris_are_rejected() {
        for uri in [
            "http://x/y",
            "file://server/share/r",
            "file:relative/r",
            "resources",
            "file:///tmp/%zz",
            "file:///tmp/%2",
            "",
        ] {
            let e = resource_dir(uri).unwrap_err();
            assert!(e.contains("expected a file URI"), "{uri}: {e}");
        }
    }
}
