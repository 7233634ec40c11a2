//! The browser side: the HTTP server on loopback (fed by a fake daemon), the live view of the
//! real daemon (`daemon`), `vmp view`, and the page in real headless Chromium.

mod browser;
mod cdp;
mod daemon;
mod fake;
mod http;
mod output_string;
mod view;
