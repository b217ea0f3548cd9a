//! pneuhyd
