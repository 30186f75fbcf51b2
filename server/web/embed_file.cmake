# cmake -DIN=<file> -DOUT=<file.cc> -DNAME=<symbol> -P embed_file.cmake
# Writes OUT defining `extern const char shipctl::NAME[]` (IN's bytes, then a
# NUL: a string literal) and `extern const size_t shipctl::NAME##Size`
# (without the NUL), so that
# a file of the tree (the live view's page) is built into the binary.
file(READ "${IN}" hex HEX)
string(LENGTH "${hex}" hex_length)
math(EXPR size "${hex_length} / 2")
# One \xHH escape a byte, 8 bytes a line of adjacent string literals (every
# byte escaped, so no escape runs into the next character).
string(REGEX REPLACE "([0-9a-f][0-9a-f])" "\\\\x\\1" bytes "${hex}")
string(REGEX REPLACE "((\\\\x..)(\\\\x..)(\\\\x..)(\\\\x..)(\\\\x..)(\\\\x..)(\\\\x..)(\\\\x..))" "\\1\"\n\"" bytes "${bytes}")
file(WRITE "${OUT}.tmp"
  "// Generated from ${IN} by server/web/embed_file.cmake; do not edit.\n"
  "#include <cstddef>\n"
  "namespace shipctl {\n"
  "extern const char ${NAME}[];\n"
  "extern const size_t ${NAME}Size;\n"
  "const char ${NAME}[] =\n\"${bytes}\";\n"
  "const size_t ${NAME}Size = ${size};\n"
  "}  // namespace shipctl\n")
file(COPY_FILE "${OUT}.tmp" "${OUT}" ONLY_IF_DIFFERENT)
file(REMOVE "${OUT}.tmp")
