//! The few MJCF text edits dm_control makes before loading a model (quadruped's `make_model`):
//! removing named elements and setting an attribute. Each edit fails with a named error when its
//! element is not found, so a changed model file is reported rather than silently loaded.

use super::SuiteError;

/// Byte range of the element `<tag ... name="name" ...>` through its end (`/>` or the matching
/// `</tag>`, nesting counted).
fn element_span(xml: &str, tag: &str, name: &str) -> Result<(usize, usize), SuiteError> {
    let missing = || SuiteError::MissingElement {
        kind: tag.to_owned(),
        name: name.to_owned(),
    };
    let open = format!("<{tag} ");
    let named = format!("name=\"{name}\"");
    let mut from = 0;
    let start = loop {
        let at = xml[from..].find(&open).ok_or_else(missing)? + from;
        let head_end = xml[at..].find('>').ok_or_else(missing)? + at;
        if xml[at..head_end].contains(&named) {
            break at;
        }
        from = head_end;
    };
    let head_end = xml[start..].find('>').ok_or_else(missing)? + start;
    if xml[..head_end].ends_with('/') {
        return Ok((start, head_end + 1));
    }
    // Walk nested same-tag elements to the matching close.
    let close = format!("</{tag}>");
    let mut depth = 1;
    let mut at = head_end + 1;
    while depth > 0 {
        let next_open = xml[at..].find(&format!("<{tag}")).map(|i| i + at);
        let next_close = xml[at..].find(&close).ok_or_else(missing)? + at;
        match next_open {
            Some(o) if o < next_close => {
                let end = xml[o..].find('>').ok_or_else(missing)? + o;
                if !xml[..end].ends_with('/') {
                    depth += 1;
                }
                at = end + 1;
            }
            _ => {
                depth -= 1;
                at = next_close + close.len();
            }
        }
    }
    Ok((start, at))
}

/// Removes the element `<tag name="name">` (and what it contains).
pub fn remove(xml: &mut String, tag: &str, name: &str) -> Result<(), SuiteError> {
    let (a, b) = element_span(xml, tag, name)?;
    xml.replace_range(a..b, "");
    Ok(())
}

/// Removes every element `<tag .../>` (self-closing), e.g. all `rangefinder` sensors.
pub fn remove_all(xml: &mut String, tag: &str) -> usize {
    let open = format!("<{tag} ");
    let mut removed = 0;
    while let Some(a) = xml.find(&open) {
        let Some(end) = xml[a..].find("/>") else { break };
        xml.replace_range(a..a + end + 2, "");
        removed += 1;
    }
    removed
}

/// Sets attribute `attr` of `<tag name="name">` to `value`.
pub fn set_attribute(
    xml: &mut String,
    tag: &str,
    name: &str,
    attr: &str,
    value: &str,
) -> Result<(), SuiteError> {
    let (a, _) = element_span(xml, tag, name)?;
    let head_end = xml[a..].find('>').map(|i| i + a).unwrap_or(xml.len());
    let key = format!(" {attr}=\"");
    match xml[a..head_end].find(&key) {
        Some(i) => {
            let v0 = a + i + key.len();
            let v1 = xml[v0..].find('"').map(|j| j + v0).unwrap_or(v0);
            xml.replace_range(v0..v1, value);
        }
        None => xml.insert_str(a + 1 + tag.len(), &format!(" {attr}=\"{value}\"")),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edits_find_nested_elements_and_refuse_missing_ones() {
        let mut x = String::from(
            r#"<w><geom name="a" size="1"/><body name="b"><body name="c"></body><geom/></body><site name="t"/></w>"#,
        );
        remove(&mut x, "body", "b").unwrap();
        assert_eq!(x, r#"<w><geom name="a" size="1"/><site name="t"/></w>"#);
        set_attribute(&mut x, "geom", "a", "size", "10 10 .5").unwrap();
        assert!(x.contains(r#"<geom name="a" size="10 10 .5"/>"#));
        assert_eq!(remove_all(&mut x, "site"), 1);
        assert!(matches!(
            remove(&mut x, "geom", "zz"),
            Err(SuiteError::MissingElement { .. })
        ));
    }
}
