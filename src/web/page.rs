//! The page, embedded in the binary: plain HTML, CSS and JavaScript written for vmp
//! (`web/`), drawn with the 2D canvas. Nothing is fetched from elsewhere (the server's
//! Content-Security-Policy allows only its own origin) and nothing builds it.
//!
//! The script is ES modules: `view.js` (the state panel, the live stream, the replay, the
//! loop) imports `scene.js` (the 3D view), `charts.js` (the strip charts) and `common.js`
//! (what they share).

pub const INDEX: &[u8] = include_bytes!("../../web/index.html");
pub const STYLE: &[u8] = include_bytes!("../../web/view.css");
pub const ICON: &[u8] = include_bytes!("../../web/favicon.svg");

/// The page's scripts by the path they are served at.
pub const SCRIPTS: [(&str, &[u8]); 4] = [
    ("/view.js", include_bytes!("../../web/view.js")),
    ("/scene.js", include_bytes!("../../web/scene.js")),
    ("/charts.js", include_bytes!("../../web/charts.js")),
    ("/common.js", include_bytes!("../../web/common.js")),
];

/// The script served at `path`, if it is one of the page's.
pub fn script(path: &str) -> Option<&'static [u8]> {
    SCRIPTS
        .iter()
        .find(|(p, _)| *p == path)
        .map(|(_, body)| *body)
}
