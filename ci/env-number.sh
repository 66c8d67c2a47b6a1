#!/usr/bin/env bash
# Sourced by ci/*.sh: the one way a number from the environment enters a CI script.
#
#   TIMEOUT=$(env_number VBS_VCAN_TIMEOUT 900 1 86400) || exit 2
#
# Bash evaluates variable names and array subscripts inside $(( )) and [[ -gt ]], command
# substitutions included, so VBS_VCAN_TIMEOUT='a[$(touch /tmp/pwned)]' in an arithmetic
# expression runs the command. Only a value made of the digits 0-9 (checked by a glob, never by
# arithmetic) goes on; anything else stops the script with a line naming the variable.

# env_number NAME DEFAULT MIN MAX: print the value of environment variable NAME (DEFAULT when it
# is unset or empty) as a decimal integer in [MIN, MAX]; else say why on stderr and return 2.
env_number() {
  local name=$1 default=$2 min=$3 max=$4
  local value=${!name:-$default}
  case $value in
    '' | *[!0123456789]*)
      printf '%s: %s=%q is not a whole number (digits 0-9 only, %s to %s; default %s)\n' \
        "${0##*/}" "$name" "$value" "$min" "$max" "$default" >&2
      return 2
      ;;
  esac
  if [ "${#value}" -gt 9 ]; then # the glob let only digits through: safe to measure and compare
    printf '%s: %s=%s is too large (%s to %s)\n' "${0##*/}" "$name" "$value" "$min" "$max" >&2
    return 2
  fi
  value=$((10#$value)) # only digits: base 10, so 0900 is not read as octal
  if [ "$value" -lt "$min" ] || [ "$value" -gt "$max" ]; then
    printf '%s: %s=%s is out of range (%s to %s)\n' "${0##*/}" "$name" "$value" "$min" "$max" >&2
    return 2
  fi
  printf '%s\n' "$value"
}
