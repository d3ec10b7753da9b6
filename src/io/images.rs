//! Image discovery and decoding (natural sort, EXIF orientation, RGBA over white).
